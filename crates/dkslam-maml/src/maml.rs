//! First-order MAML exactly as the paper's Algorithm 1, and the plain training step, for any
//! burn module and loss.
//!
//! burn keys gradients by parameter id and a cloned module keeps its ids, so the adapted copy
//! `theta_a^m` (a clone of `theta_b` after `m` SGD steps) yields gradients that the outer
//! optimiser applies directly to `theta_b`: the first-order approximation, with no second
//! derivatives. BatchNorm running statistics are shared between a module and its clones, so the
//! adapted copies' forward passes keep `theta_b`'s statistics up to date.

use burn::module::Module;
use burn::optim::{GradientsParams, SgdConfig};
use burn::tensor::Tensor;

use crate::config::InnerStart;
use burn::optim::ModuleOptimizer;

/// The inner loop of Algorithm 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InnerLoop {
    /// `m`: SGD updates of `theta_a` per task.
    pub steps: usize,
    /// `alpha_1`.
    pub lr: f64,
    /// Where `theta_a` starts.
    pub start: InnerStart,
}

/// One outer iteration of Algorithm 1 over `tasks` (support, query) pairs.
///
/// For each task `i`: `theta_a` (a copy of `theta_b`, or the persisting `theta_a` with
/// [`InnerStart::Once`]) takes `m` SGD steps `theta_a <- theta_a - alpha_1 grad L(support_i)`;
/// then the gradient of `L(query_i)` at `theta_a^m` updates `theta_b` through `outer` with rate
/// `alpha_2`. `loss` returns the scalar loss and whatever the caller logs; the query logs are
/// returned. `theta_a` is the persisting copy for [`InnerStart::Once`] (pass `None` the first
/// time); it is returned for the next iteration.
#[allow(clippy::too_many_arguments)] // the quantities of Algorithm 1, named as there
pub fn fomaml_iteration<M, T, L>(
    mut theta_b: M,
    mut theta_a: Option<M>,
    outer: &mut ModuleOptimizer,
    alpha_2: f64,
    inner: &InnerLoop,
    tasks: &[(T, T)],
    mut loss: impl FnMut(&M, &T) -> (Tensor<1>, L),
) -> (M, Option<M>, Vec<L>)
where
    M: Module + Clone,
{
    let mut logs = Vec::with_capacity(tasks.len());
    for (support, query) in tasks {
        let mut fast = match (inner.start, theta_a.take()) {
            (InnerStart::Once, Some(a)) => a,
            _ => theta_b.clone(),
        };
        let mut sgd = SgdConfig::new().init();
        for _ in 0..inner.steps {
            let (l, _) = loss(&fast, support);
            let grads = GradientsParams::from_grads(l.backward(), &fast);
            fast = sgd.step(inner.lr, fast, grads);
        }
        let (l, log) = loss(&fast, query);
        let grads = GradientsParams::from_grads(l.backward(), &fast);
        theta_b = outer.step(alpha_2, theta_b, grads);
        logs.push(log);
        if inner.start == InnerStart::Once {
            theta_a = Some(fast);
        }
    }
    (theta_b, theta_a, logs)
}

/// One plain step: the gradient of `loss(model, batch)` through `optim` with rate `lr`.
pub fn plain_step<M, T, L>(
    model: M,
    optim: &mut ModuleOptimizer,
    lr: f64,
    batch: &T,
    mut loss: impl FnMut(&M, &T) -> (Tensor<1>, L),
) -> (M, L)
where
    M: Module + Clone,
{
    let (l, log) = loss(&model, batch);
    let grads = GradientsParams::from_grads(l.backward(), &model);
    (optim.step(lr, model, grads), log)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::{Device, TensorData};

    /// A one-weight network `y = w x` (no bias), `w` set to `w0`.
    fn tiny(w0: f32, device: &Device) -> Linear {
        let mut lin = LinearConfig::new(1, 1).with_bias(false).init(device);
        let id = lin.weight.id;
        lin.weight = burn::module::Param::initialized(
            id,
            Tensor::<2>::from_data(TensorData::new(vec![w0], [1, 1]), device).require_grad(),
        );
        lin
    }

    fn weight(l: &Linear) -> f64 {
        l.weight.val().into_data().try_to_vec::<f32>().unwrap()[0] as f64
    }

    /// `(w x - y)^2` for one sample `(x, y)`.
    fn sq_loss(m: &Linear, s: &(f32, f32)) -> (Tensor<1>, ()) {
        let device = m.weight.val().device();
        let x = Tensor::<2>::from_data(TensorData::new(vec![s.0], [1, 1]), &device);
        let y = Tensor::<2>::from_data(TensorData::new(vec![s.1], [1, 1]), &device);
        ((m.forward(x) - y).powf_scalar(2.0).sum(), ())
    }

    #[test]
    fn one_iteration_moves_theta_b_by_the_query_gradient_at_theta_a_m() {
        let device = Device::flex().autodiff();
        let (w0, a1, a2, m) = (0.5f64, 0.1f64, 0.05f64, 4);
        let (support, query) = ((2.0f32, 3.0f32), (1.0f32, -1.0f32));
        // By hand: d/dw (w x - y)^2 = 2 x (w x - y).
        let mut wa = w0;
        for _ in 0..m {
            wa -= a1 * 2.0 * support.0 as f64 * (wa * support.0 as f64 - support.1 as f64);
        }
        let g_query = 2.0 * query.0 as f64 * (wa * query.0 as f64 - query.1 as f64);
        let want = w0 - a2 * g_query;

        let theta_b = tiny(w0 as f32, &device);
        let mut outer = SgdConfig::new().init();
        let inner = InnerLoop {
            steps: m,
            lr: a1,
            start: InnerStart::Task,
        };
        let (theta_b, theta_a, logs) = fomaml_iteration(
            theta_b,
            None,
            &mut outer,
            a2,
            &inner,
            &[(support, query)],
            sq_loss,
        );
        assert!(theta_a.is_none());
        assert_eq!(logs.len(), 1);
        let got = weight(&theta_b);
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        // Not the plain gradient at theta_b, and not theta_a^m itself.
        let plain = w0 - a2 * 2.0 * query.0 as f64 * (w0 * query.0 as f64 - query.1 as f64);
        assert!((got - plain).abs() > 1e-3 && (got - wa).abs() > 1e-3);
    }

    #[test]
    fn tasks_adapt_from_theta_b_or_from_the_persisting_theta_a() {
        let device = Device::flex().autodiff();
        let (w0, a1, a2) = (0.2f64, 0.05f64, 0.1f64);
        let tasks = [
            ((1.0f32, 2.0f32), (1.0f32, 1.0f32)),
            ((2.0, 1.0), (1.0, 0.0)),
        ];
        let grad = |w: f64, s: (f32, f32)| 2.0 * s.0 as f64 * (w * s.0 as f64 - s.1 as f64);
        for start in [InnerStart::Task, InnerStart::Once] {
            let (mut wb, mut wa) = (w0, w0);
            for (s, q) in tasks {
                if start == InnerStart::Task {
                    wa = wb;
                }
                wa -= a1 * grad(wa, s);
                wb -= a2 * grad(wa, q);
            }
            let inner = InnerLoop {
                steps: 1,
                lr: a1,
                start,
            };
            let mut outer = SgdConfig::new().init();
            let (b, a, _) = fomaml_iteration(
                tiny(w0 as f32, &device),
                None,
                &mut outer,
                a2,
                &inner,
                &tasks,
                sq_loss,
            );
            assert!((weight(&b) - wb).abs() < 1e-6, "{start:?}");
            assert_eq!(a.is_some(), start == InnerStart::Once);
            if let Some(a) = a {
                assert!((weight(&a) - wa).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn a_plain_step_is_gradient_descent() {
        let device = Device::flex().autodiff();
        let mut sgd = SgdConfig::new().init();
        let (m, ()) = plain_step(tiny(1.0, &device), &mut sgd, 0.1, &(2.0, 1.0), sq_loss);
        // 1 - 0.1 * 2 * 2 * (2 - 1).
        assert!((weight(&m) - 0.6).abs() < 1e-6);
    }
}
