//! The Levenberg-Marquardt trust-region strategy of Ceres: after a step with gain ratio `rho`
//! (actual over predicted cost decrease) the radius is divided by `max(1/3, 1 - (2 rho - 1)^3)`;
//! after a rejected step it is divided by a factor that doubles with every consecutive rejection.
//! The damping added to the Hessian diagonal is `1 / radius` times the (clamped) diagonal.

use crate::options::{BaOptions, Termination};

/// The stop implied by the gradient at a new linearisation point: a numerical failure when a
/// component is not finite, convergence when its max-norm is at most `tolerance`.
pub(crate) fn gradient_stop<'a>(
    gradient: impl Iterator<Item = &'a f64>,
    tolerance: f64,
) -> Option<Termination> {
    let max = gradient.fold(0.0f64, |m, v| m.max(v.abs()));
    if !max.is_finite() {
        Some(Termination::NumericalFailure)
    } else if max <= tolerance {
        Some(Termination::GradientTolerance)
    } else {
        None
    }
}

/// Initial and reset value of the rejection factor.
const INITIAL_DECREASE_FACTOR: f64 = 2.0;
/// Lower bound on the radius's shrink divisor after a poor accepted step.
const MIN_SHRINK: f64 = 1.0 / 3.0;

#[derive(Clone, Copy, Debug)]
pub(crate) struct TrustRegion {
    radius: f64,
    decrease_factor: f64,
    max_radius: f64,
    min_radius: f64,
}

impl TrustRegion {
    pub(crate) fn new(options: &BaOptions) -> Self {
        Self::with_radius(
            options.initial_trust_region_radius,
            options.min_trust_region_radius,
            options.max_trust_region_radius,
        )
    }

    pub(crate) fn with_radius(initial: f64, min_radius: f64, max_radius: f64) -> Self {
        Self {
            radius: initial,
            decrease_factor: INITIAL_DECREASE_FACTOR,
            max_radius,
            min_radius,
        }
    }

    pub(crate) fn radius(&self) -> f64 {
        self.radius
    }

    /// An accepted step with gain ratio `rho`.
    pub(crate) fn accept(&mut self, rho: f64) {
        let t = 2.0 * rho - 1.0;
        let shrink = (1.0 - t * t * t).max(MIN_SHRINK);
        self.radius = (self.radius / shrink).min(self.max_radius);
        self.decrease_factor = INITIAL_DECREASE_FACTOR;
    }

    /// A rejected step; `false` when the radius has collapsed below its minimum.
    pub(crate) fn reject(&mut self) -> bool {
        self.radius /= self.decrease_factor;
        self.decrease_factor *= 2.0;
        self.radius >= self.min_radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn good_steps_grow_and_rejections_shrink_ever_faster() {
        let mut tr = TrustRegion::with_radius(1e4, 1e-32, 1e16);
        tr.accept(1.0);
        assert!((tr.radius() - 3e4).abs() < 1e-6);
        tr.accept(0.5);
        assert!((tr.radius() - 3e4).abs() < 1e-6);
        assert!(tr.reject());
        assert!((tr.radius() - 1.5e4).abs() < 1e-6);
        assert!(tr.reject());
        assert!((tr.radius() - 3.75e3).abs() < 1e-6);
        let mut tiny = TrustRegion::with_radius(1e-31, 1e-32, 1.0);
        // 1e-31 -> 5e-32 -> 1.25e-32 -> 1.6e-33 (below the minimum)
        assert!(tiny.reject());
        assert!(tiny.reject());
        assert!(!tiny.reject());
    }
}
