//! Solver options and the report of a solve.

use std::time::Duration;

use crate::error::{BaError, Result};
use crate::kernel::RobustKernel;

/// Chi-square threshold at 95 % for 2 degrees of freedom: a reprojection residual whose
/// information-weighted squared norm exceeds it is marked an outlier (ORB-SLAM's 5.991).
pub const CHI2_2DOF_95: f64 = 5.991;

/// How the monocular gauge freedom (7 degrees: a similarity of the whole scene) is removed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Gauge {
    /// Only what the problem marks fixed is fixed; any remaining freedom is held by the
    /// Levenberg-Marquardt damping (fine for local BA with fixed neighbours).
    #[default]
    AsMarked,
    /// Also fix the pose of the first camera (index order) that is not already fixed. The scale
    /// stays free (damped), as in ORB-SLAM's global BA.
    FixFirstPose,
    /// Fix the first camera's pose and hold the scale: after every accepted step the scene is
    /// scaled about that camera's centre so that the distance to the second camera's centre
    /// keeps its initial value. Reprojection errors are invariant to this, so the cost is
    /// unchanged. Needs two cameras with distinct centres and no fixed points.
    FixFirstPoseAndScale,
    /// Fix the poses of the first two cameras (this fixes the scale too).
    FixFirstTwoPoses,
    /// [`Gauge::AsMarked`], except that when the marks leave the scale free (no point fixed
    /// and at most one camera fixed, camera 0) it is held as by
    /// [`Gauge::FixFirstPoseAndScale`]. A monocular local BA right after initialisation has
    /// only the first keyframe fixed; with a free scale, far points and a short baseline let
    /// it shrink the cameras towards the fixed one, which fits noise better and ruins the
    /// scale of everything tracked afterwards.
    AsMarkedHoldScale,
}

/// Which sparse Cholesky factorisation the reduced camera system uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LinearSolver {
    /// faer's choice from the symbolic analysis: supernodal when the flop count per non-zero
    /// of the factor is high (dense-ish systems), simplicial otherwise.
    #[default]
    Auto,
    /// Force the simplicial (column by column) factorisation.
    Simplicial,
    /// Force the supernodal (dense block) factorisation.
    Supernodal,
}

/// Options of [`crate::solve`]; every field has a documented default ([`BaOptions::default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaOptions {
    /// Maximum number of LM iterations, accepted or not (default 50).
    pub max_iterations: usize,
    /// Stop when the relative cost decrease of an accepted step is below this (default 1e-6,
    /// as Ceres).
    pub function_tolerance: f64,
    /// Stop when the max-norm of the gradient is below this (default 1e-10, as Ceres).
    pub gradient_tolerance: f64,
    /// Stop when `|dx| <= parameter_tolerance * (|x| + parameter_tolerance)` (default 1e-8).
    pub parameter_tolerance: f64,
    /// Initial trust-region radius; the damping is `1/radius` times the Hessian diagonal
    /// (default 1e4, as Ceres).
    pub initial_trust_region_radius: f64,
    /// The radius never grows beyond this (default 1e16).
    pub max_trust_region_radius: f64,
    /// Below this radius the solve stops with [`Termination::NumericalFailure`] (default 1e-32).
    pub min_trust_region_radius: f64,
    /// A step is accepted when actual/predicted cost decrease exceeds this (default 1e-3).
    pub min_relative_decrease: f64,
    /// Hessian diagonal entries are clamped to `[min_diagonal, max_diagonal]` for the damping
    /// (defaults 1e-6 and 1e32, as Ceres).
    pub min_diagonal: f64,
    /// See [`BaOptions::min_diagonal`].
    pub max_diagonal: f64,
    /// The robust kernel on every reprojection residual (default none).
    pub kernel: RobustKernel,
    /// After the solve, observations with `information * |r|^2` above this are reported as
    /// outliers (default `Some(5.991)`, chi-square 95 % for 2 dof); `None` marks none.
    pub outlier_chi2: Option<f64>,
    /// Gauge handling (default [`Gauge::AsMarked`]).
    pub gauge: Gauge,
    /// Sparse Cholesky variant (default [`LinearSolver::Auto`]).
    pub linear_solver: LinearSolver,
    /// Worker threads; 0 uses rayon's global pool (default 0). Results do not depend on it.
    pub threads: usize,
}

impl Default for BaOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-8,
            initial_trust_region_radius: 1e4,
            max_trust_region_radius: 1e16,
            min_trust_region_radius: 1e-32,
            min_relative_decrease: 1e-3,
            min_diagonal: 1e-6,
            max_diagonal: 1e32,
            kernel: RobustKernel::None,
            outlier_chi2: Some(CHI2_2DOF_95),
            gauge: Gauge::AsMarked,
            linear_solver: LinearSolver::Auto,
            threads: 0,
        }
    }
}

fn positive(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(BaError::InvalidOptions {
            field,
            reason: format!("must be finite and positive, got {v}"),
        })
    }
}

/// The option `lo` must not exceed the option `hi`.
fn at_most((field, lo): (&'static str, f64), (hi_field, hi): (&'static str, f64)) -> Result<()> {
    if lo > hi {
        return Err(BaError::InvalidOptions {
            field,
            reason: format!("exceeds {hi_field}"),
        });
    }
    Ok(())
}

fn non_negative(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(BaError::InvalidOptions {
            field,
            reason: format!("must be finite and non-negative, got {v}"),
        })
    }
}

impl BaOptions {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        non_negative("function_tolerance", self.function_tolerance)?;
        non_negative("gradient_tolerance", self.gradient_tolerance)?;
        non_negative("parameter_tolerance", self.parameter_tolerance)?;
        positive(
            "initial_trust_region_radius",
            self.initial_trust_region_radius,
        )?;
        positive("max_trust_region_radius", self.max_trust_region_radius)?;
        positive("min_trust_region_radius", self.min_trust_region_radius)?;
        at_most(
            (
                "initial_trust_region_radius",
                self.initial_trust_region_radius,
            ),
            ("max_trust_region_radius", self.max_trust_region_radius),
        )?;
        if !(self.min_relative_decrease.is_finite()
            && (0.0..1.0).contains(&self.min_relative_decrease))
        {
            return Err(BaError::InvalidOptions {
                field: "min_relative_decrease",
                reason: format!("must be in [0, 1), got {}", self.min_relative_decrease),
            });
        }
        positive("min_diagonal", self.min_diagonal)?;
        positive("max_diagonal", self.max_diagonal)?;
        at_most(
            ("min_diagonal", self.min_diagonal),
            ("max_diagonal", self.max_diagonal),
        )?;
        if !self.kernel.is_valid() {
            return Err(BaError::InvalidOptions {
                field: "kernel",
                reason: format!("parameter must be finite and positive: {:?}", self.kernel),
            });
        }
        if let Some(t) = self.outlier_chi2 {
            positive("outlier_chi2", t)?;
        }
        Ok(())
    }
}

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The relative cost decrease fell below [`BaOptions::function_tolerance`].
    FunctionTolerance,
    /// The gradient fell below [`BaOptions::gradient_tolerance`].
    GradientTolerance,
    /// The step fell below [`BaOptions::parameter_tolerance`].
    ParameterTolerance,
    /// [`BaOptions::max_iterations`] were used up.
    MaxIterations,
    /// Nothing to optimise (no variable parameter with an observation); the cost is reported.
    NoVariables,
    /// The cost or the linear system became non-finite, or the trust region collapsed; the
    /// parameters are those of the last accepted step.
    NumericalFailure,
}

impl Termination {
    /// A converged stop (one of the three tolerances).
    pub fn is_converged(&self) -> bool {
        matches!(
            self,
            Self::FunctionTolerance | Self::GradientTolerance | Self::ParameterTolerance
        )
    }
}

/// Time spent in each phase of a solve (summed over iterations).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Building index structures, the block pattern and the symbolic factorisation.
    pub setup: Duration,
    /// Residuals and Jacobians, gradient and Hessian blocks.
    pub linearize: Duration,
    /// Point-block inversion and the reduced camera system (Schur complement).
    pub schur: Duration,
    /// Numeric sparse Cholesky factorisation and the triangular solves.
    pub factorize: Duration,
    /// Back-substitution of the point updates and the model cost.
    pub back_substitute: Duration,
    /// Evaluating the cost at candidate steps.
    pub evaluate: Duration,
    /// The whole call.
    pub total: Duration,
}

/// The outcome of a solve.
#[derive(Clone, Debug, PartialEq)]
pub struct BaReport {
    /// Robust cost `0.5 * sum rho(info * |r|^2)` at the start.
    pub initial_cost: f64,
    /// Robust cost at the end.
    pub final_cost: f64,
    /// LM iterations, accepted and rejected.
    pub iterations: usize,
    /// Accepted iterations.
    pub successful_iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
    /// Observations that could not be projected at the end (left out of the cost).
    pub invalid_observations: usize,
    /// Observations above [`BaOptions::outlier_chi2`] at the end (indices into the problem).
    pub outliers: Vec<usize>,
    /// Size of the reduced camera system.
    pub reduced_dimension: usize,
    /// Whether faer chose (or was told to use) the supernodal factorisation.
    pub supernodal: bool,
    /// Time per phase.
    pub timings: Timings,
}

impl BaReport {
    /// True when the result can be used: it converged or ran out of iterations with a finite
    /// cost that did not increase.
    pub fn is_usable(&self) -> bool {
        let finite = self.final_cost.is_finite();
        match self.termination {
            Termination::NumericalFailure => false,
            Termination::NoVariables => finite,
            _ => finite && self.final_cost <= self.initial_cost * (1.0 + 1e-12),
        }
    }

    /// Mean time per iteration.
    pub fn time_per_iteration(&self) -> Duration {
        if self.iterations == 0 {
            Duration::ZERO
        } else {
            self.timings.total / self.iterations as u32
        }
    }
}
