//! Pose-graph optimisation over SE(3) or Sim(3): the essential graph after a loop closure
//! (Sim(3), so that scale drift is corrected) and classic SE(3) benchmarks (sphere2500,
//! parking garage).
//!
//! Nodes hold `world_from_node` poses `T_i`. An edge `(i, j)` measures `Z = T_i^-1 T_j` (node j
//! in node i's frame) with an information matrix `Omega` (tangent order `[rho, phi]` or
//! `[rho, phi, sigma]`). Residual `r = log(Z^-1 T_i^-1 T_j)`, cost `0.5 sum rho(r^T Omega r)`.
//! Updates are right perturbations `T <- T exp(delta)`, with the analytic Jacobians
//! `dr/d delta_j = J_r^-1(r)` and `dr/d delta_i = -J_l^-1(r) Ad(Z^-1)`.
//! The normal equations are solved by LM with faer's sparse Cholesky (symbolic analysis once).

use std::time::{Duration, Instant};

use dkslam_geom::{Se3, Sim3};
use nalgebra::{SMatrix, SVector};

use crate::error::{BaError, Result};
use crate::kernel::RobustKernel;
use crate::linear::BlockSystem;
use crate::options::{LinearSolver, Termination};
use crate::trust_region::{gradient_stop, TrustRegion};

/// A Lie group usable as pose-graph node (implemented for [`Se3`], `D = 6`, and [`Sim3`],
/// `D = 7`).
pub trait PoseGraphGroup<const D: usize>: Copy + Send + Sync + std::fmt::Debug {
    /// The identity.
    fn identity() -> Self;
    /// `self * other`.
    fn compose(&self, other: &Self) -> Self;
    /// The inverse.
    fn inverse(&self) -> Self;
    /// The exponential map.
    fn exp(xi: &SVector<f64, D>) -> Self;
    /// The logarithm.
    fn log(&self) -> SVector<f64, D>;
    /// The adjoint: `T exp(xi) T^-1 = exp(Ad(T) xi)`.
    fn adjoint(&self) -> SMatrix<f64, D, D>;
    /// `(J_l^-1(xi), J_r^-1(xi))`.
    fn jacobian_inverses(xi: &SVector<f64, D>) -> (SMatrix<f64, D, D>, SMatrix<f64, D, D>);
    /// Every component finite (and, for Sim(3), a positive scale).
    fn is_valid(&self) -> bool;
}

impl PoseGraphGroup<6> for Se3 {
    fn identity() -> Self {
        Se3::identity()
    }
    fn compose(&self, other: &Self) -> Self {
        Se3::compose(self, other)
    }
    fn inverse(&self) -> Self {
        Se3::inverse(self)
    }
    fn exp(xi: &SVector<f64, 6>) -> Self {
        Se3::exp(xi)
    }
    fn log(&self) -> SVector<f64, 6> {
        Se3::log(self)
    }
    fn adjoint(&self) -> SMatrix<f64, 6, 6> {
        Se3::adjoint(self)
    }
    fn jacobian_inverses(xi: &SVector<f64, 6>) -> (SMatrix<f64, 6, 6>, SMatrix<f64, 6, 6>) {
        (
            Se3::left_jacobian_inverse(xi),
            Se3::right_jacobian_inverse(xi),
        )
    }
    fn is_valid(&self) -> bool {
        self.translation.iter().all(|v| v.is_finite())
            && self.rotation.coords.iter().all(|v| v.is_finite())
    }
}

impl PoseGraphGroup<7> for Sim3 {
    fn identity() -> Self {
        Sim3::identity()
    }
    fn compose(&self, other: &Self) -> Self {
        Sim3::compose(self, other)
    }
    fn inverse(&self) -> Self {
        Sim3::inverse(self)
    }
    fn exp(xi: &SVector<f64, 7>) -> Self {
        Sim3::exp(xi)
    }
    fn log(&self) -> SVector<f64, 7> {
        Sim3::log(self)
    }
    fn adjoint(&self) -> SMatrix<f64, 7, 7> {
        Sim3::adjoint(self)
    }
    /// The series `I -+ ad/2 + ad^2/12 - ad^4/720` (error O(|xi|^6)): residuals of a pose graph
    /// near its optimum are small, and the exact inverse costs a 7x7 series and an LU per edge.
    fn jacobian_inverses(xi: &SVector<f64, 7>) -> (SMatrix<f64, 7, 7>, SMatrix<f64, 7, 7>) {
        let a = Sim3::ad(xi);
        let a2 = a * a;
        let even = SMatrix::<f64, 7, 7>::identity() + a2 / 12.0 - a2 * a2 / 720.0;
        (even - a * 0.5, even + a * 0.5)
    }
    fn is_valid(&self) -> bool {
        self.translation.iter().all(|v| v.is_finite())
            && self.rotation.coords.iter().all(|v| v.is_finite())
            && self.scale.is_finite()
            && self.scale > 0.0
    }
}

/// One relative-pose measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphEdge<G, const D: usize> {
    /// Node `i`.
    pub from: usize,
    /// Node `j`.
    pub to: usize,
    /// The measured `T_i^-1 T_j`.
    pub from_from_to: G,
    /// Information of the residual (symmetric positive semi-definite).
    pub information: SMatrix<f64, D, D>,
}

/// A pose graph with `world_from_node` nodes.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraph<G, const D: usize> {
    /// `world_from_node` per node.
    pub nodes: Vec<G>,
    /// Nodes held fixed. If none is, node 0 is held fixed (the gauge).
    pub fixed: Vec<bool>,
    /// The measurements.
    pub edges: Vec<PoseGraphEdge<G, D>>,
}

/// An SE(3) pose graph.
pub type Se3PoseGraph = PoseGraph<Se3, 6>;
/// A Sim(3) pose graph (the essential graph of a monocular map).
pub type Sim3PoseGraph = PoseGraph<Sim3, 7>;

/// Options of [`PoseGraph::optimize`] (defaults in [`PoseGraphOptions::default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphOptions {
    /// Maximum LM iterations (default 100).
    pub max_iterations: usize,
    /// Relative cost decrease to stop at (default 1e-9).
    pub function_tolerance: f64,
    /// Max-norm of the gradient to stop at (default 1e-10).
    pub gradient_tolerance: f64,
    /// Relative step size to stop at (default 1e-10).
    pub parameter_tolerance: f64,
    /// Initial trust-region radius (default 1e4).
    pub initial_trust_region_radius: f64,
    /// Robust kernel on `r^T Omega r` (default none; use Huber/Cauchy against false loops).
    pub kernel: RobustKernel,
    /// Sparse Cholesky variant (default auto).
    pub linear_solver: LinearSolver,
}

impl Default for PoseGraphOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            function_tolerance: 1e-9,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-10,
            initial_trust_region_radius: 1e4,
            kernel: RobustKernel::None,
            linear_solver: LinearSolver::Auto,
        }
    }
}

/// Relative tolerance of the positive semi-definiteness check of an information matrix.
const PSD_TOLERANCE: f64 = 1e-9;

/// Symmetric, and positive definite after adding a tiny multiple of the identity.
pub(crate) fn is_positive_semi_definite<const D: usize>(m: &SMatrix<f64, D, D>) -> bool {
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if scale == 0.0 {
        return true;
    }
    let symmetric = (m - m.transpose())
        .iter()
        .all(|v| v.abs() <= PSD_TOLERANCE * scale);
    symmetric
        && (m + SMatrix::<f64, D, D>::identity() * (PSD_TOLERANCE * scale))
            .cholesky()
            .is_some()
}

/// Lower and upper bounds of the trust-region radius.
const MIN_RADIUS: f64 = 1e-32;
const MAX_RADIUS: f64 = 1e16;
/// Clamp of the Hessian diagonal used for damping.
const MIN_DIAGONAL: f64 = 1e-6;
const MAX_DIAGONAL: f64 = 1e32;
/// A step is accepted above this gain ratio.
const MIN_RELATIVE_DECREASE: f64 = 1e-3;

/// The outcome of [`PoseGraph::optimize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseGraphReport {
    /// Cost at the start.
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// Iterations, accepted or not.
    pub iterations: usize,
    /// Accepted iterations.
    pub successful_iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
    /// Dimension of the linear system.
    pub dimension: usize,
    /// Wall time.
    pub total_time: Duration,
}

impl<G: PoseGraphGroup<D>, const D: usize> Default for PoseGraph<G, D> {
    fn default() -> Self {
        Self {
            nodes: Vec::new(),
            fixed: Vec::new(),
            edges: Vec::new(),
        }
    }
}

impl<G: PoseGraphGroup<D>, const D: usize> PoseGraph<G, D> {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a variable node.
    pub fn add_node(&mut self, world_from_node: G) -> usize {
        self.nodes.push(world_from_node);
        self.fixed.push(false);
        self.nodes.len() - 1
    }

    /// Adds an edge measuring `T_from^-1 T_to`.
    pub fn add_edge(
        &mut self,
        from: usize,
        to: usize,
        from_from_to: G,
        information: SMatrix<f64, D, D>,
    ) {
        self.edges.push(PoseGraphEdge {
            from,
            to,
            from_from_to,
            information,
        });
    }

    /// Checks indices and finiteness; the error names the node or edge.
    pub fn validate(&self) -> Result<()> {
        if self.fixed.len() != self.nodes.len() {
            return Err(BaError::InvalidProblem(format!(
                "pose graph: {} fixed flags for {} nodes",
                self.fixed.len(),
                self.nodes.len()
            )));
        }
        for (i, n) in self.nodes.iter().enumerate() {
            if !n.is_valid() {
                return Err(BaError::InvalidProblem(format!(
                    "pose graph node {i}: pose is not finite (or scale not positive)"
                )));
            }
        }
        for (k, e) in self.edges.iter().enumerate() {
            if e.from >= self.nodes.len() || e.to >= self.nodes.len() {
                return Err(BaError::InvalidProblem(format!(
                    "pose graph edge {k}: node {} or {} out of range ({} nodes)",
                    e.from,
                    e.to,
                    self.nodes.len()
                )));
            }
            if e.from == e.to {
                return Err(BaError::InvalidProblem(format!(
                    "pose graph edge {k}: connects node {} to itself",
                    e.from
                )));
            }
            if !e.from_from_to.is_valid() || !e.information.iter().all(|v| v.is_finite()) {
                return Err(BaError::InvalidProblem(format!(
                    "pose graph edge {k}: measurement or information is not finite"
                )));
            }
            if !is_positive_semi_definite(&e.information) {
                return Err(BaError::InvalidProblem(format!(
                    "pose graph edge {k} ({} -> {}): information matrix is not symmetric positive semi-definite",
                    e.from, e.to
                )));
            }
        }
        Ok(())
    }

    /// The residual of one edge at the given nodes.
    fn residual(nodes: &[G], e: &PoseGraphEdge<G, D>) -> SVector<f64, D> {
        e.from_from_to
            .inverse()
            .compose(&nodes[e.from].inverse())
            .compose(&nodes[e.to])
            .log()
    }

    fn cost_of(nodes: &[G], edges: &[PoseGraphEdge<G, D>], kernel: &RobustKernel) -> f64 {
        edges
            .iter()
            .map(|e| {
                let r = Self::residual(nodes, e);
                0.5 * kernel.rho((r.transpose() * e.information * r)[0])
            })
            .sum()
    }

    /// `0.5 sum r^T Omega r` at the current nodes (no robust kernel).
    pub fn cost(&self) -> f64 {
        Self::cost_of(&self.nodes, &self.edges, &RobustKernel::None)
    }

    /// The residual and its two Jacobians (for tests and for users who build their own solver).
    pub fn edge_jacobians(
        nodes: &[G],
        e: &PoseGraphEdge<G, D>,
    ) -> (SVector<f64, D>, SMatrix<f64, D, D>, SMatrix<f64, D, D>) {
        let r = Self::residual(nodes, e);
        let (jl_inv, jr_inv) = G::jacobian_inverses(&r);
        let ji = -(jl_inv * e.from_from_to.inverse().adjoint());
        (r, ji, jr_inv)
    }

    /// Optimises the nodes in place.
    pub fn optimize(&mut self, options: &PoseGraphOptions) -> Result<PoseGraphReport> {
        self.validate()?;
        if !options.kernel.is_valid() {
            return Err(BaError::InvalidOptions {
                field: "kernel",
                reason: format!(
                    "parameter must be finite and positive: {:?}",
                    options.kernel
                ),
            });
        }
        let t0 = Instant::now();
        let any_fixed = self.fixed.iter().any(|f| *f);
        let mut var = vec![None; self.nodes.len()];
        let mut n_var = 0;
        for (i, f) in self.fixed.iter().enumerate() {
            let gauge = !any_fixed && i == 0;
            if !*f && !gauge {
                var[i] = Some(n_var);
                n_var += 1;
            }
        }
        let kernel = options.kernel;
        let initial_cost = Self::cost_of(&self.nodes, &self.edges, &kernel);
        let mut report = PoseGraphReport {
            initial_cost,
            final_cost: initial_cost,
            iterations: 0,
            successful_iterations: 0,
            termination: Termination::NoVariables,
            dimension: n_var * D,
            total_time: Duration::ZERO,
        };
        if n_var == 0 || !initial_cost.is_finite() {
            if !initial_cost.is_finite() {
                report.termination = Termination::NumericalFailure;
            }
            report.total_time = t0.elapsed();
            return Ok(report);
        }
        // Block pattern: diagonal of every variable node, one block per connected pair.
        let mut slots = std::collections::BTreeMap::new();
        for i in 0..n_var {
            slots.insert((i, i), 0usize);
        }
        for e in &self.edges {
            if let (Some(a), Some(b)) = (var[e.from], var[e.to]) {
                slots.insert((a.max(b), a.min(b)), 0);
            }
        }
        let blocks: Vec<(usize, usize)> = slots.keys().copied().collect();
        for (k, v) in slots.values_mut().enumerate() {
            *v = k;
        }
        let mut system = BlockSystem::new(n_var, D, &blocks, options.linear_solver)?;
        let mut hess = vec![SMatrix::<f64, D, D>::zeros(); blocks.len()];
        let mut grad = vec![SVector::<f64, D>::zeros(); n_var];
        let mut values = vec![0.0; blocks.len() * D * D];
        let mut rhs = vec![0.0; n_var * D];
        let mut tr =
            TrustRegion::with_radius(options.initial_trust_region_radius, MIN_RADIUS, MAX_RADIUS);
        let mut cost = initial_cost;
        let mut relinearize = true;
        report.termination = Termination::MaxIterations;
        let mut candidate = self.nodes.clone();
        while report.iterations < options.max_iterations {
            if relinearize {
                hess.iter_mut().for_each(|h| *h = SMatrix::zeros());
                grad.iter_mut().for_each(|g| *g = SVector::zeros());
                for e in &self.edges {
                    let (vi, vj) = (var[e.from], var[e.to]);
                    if vi.is_none() && vj.is_none() {
                        continue;
                    }
                    let (r, ji, jj) = Self::edge_jacobians(&self.nodes, e);
                    let chi2 = (r.transpose() * e.information * r)[0];
                    let w = e.information * kernel.weight(chi2);
                    if let Some(a) = vi {
                        hess[slots[&(a, a)]] += ji.transpose() * w * ji;
                        grad[a] += ji.transpose() * w * r;
                    }
                    if let Some(b) = vj {
                        hess[slots[&(b, b)]] += jj.transpose() * w * jj;
                        grad[b] += jj.transpose() * w * r;
                    }
                    if let (Some(a), Some(b)) = (vi, vj) {
                        if a > b {
                            hess[slots[&(a, b)]] += ji.transpose() * w * jj;
                        } else {
                            hess[slots[&(b, a)]] += jj.transpose() * w * ji;
                        }
                    }
                }
                relinearize = false;
                let gradient = grad.iter().flat_map(|g| g.iter());
                if let Some(stop) = gradient_stop(gradient, options.gradient_tolerance) {
                    report.termination = stop;
                    break;
                }
            }
            report.iterations += 1;
            let lambda = 1.0 / tr.radius();
            for (k, (&(i, j), h)) in blocks.iter().zip(&hess).enumerate() {
                let mut m = *h;
                if i == j {
                    for d in 0..D {
                        m[(d, d)] += lambda * h[(d, d)].clamp(MIN_DIAGONAL, MAX_DIAGONAL);
                    }
                }
                values[k * D * D..(k + 1) * D * D].copy_from_slice(m.as_slice());
            }
            for (k, g) in grad.iter().enumerate() {
                for d in 0..D {
                    rhs[k * D + d] = -g[d];
                }
            }
            system.assemble(&values);
            if !system.factorize_and_solve(&mut rhs) {
                if !tr.reject() {
                    report.termination = Termination::NumericalFailure;
                    break;
                }
                continue;
            }
            // predicted decrease: -(g.dx + 0.5 dx^T H dx) with the undamped H
            let mut g_dx = 0.0;
            for (k, g) in grad.iter().enumerate() {
                for d in 0..D {
                    g_dx += g[d] * rhs[k * D + d];
                }
            }
            let mut dx_h_dx = 0.0;
            for (&(i, j), h) in blocks.iter().zip(&hess) {
                let xi = SVector::<f64, D>::from_column_slice(&rhs[i * D..(i + 1) * D]);
                let xj = SVector::<f64, D>::from_column_slice(&rhs[j * D..(j + 1) * D]);
                let v = (xi.transpose() * h * xj)[0];
                dx_h_dx += if i == j { v } else { 2.0 * v };
            }
            let predicted = -(g_dx + 0.5 * dx_h_dx);
            let step_norm = rhs.iter().map(|v| v * v).sum::<f64>().sqrt();
            let x_norm = self
                .nodes
                .iter()
                .map(|n| n.log().norm_squared())
                .sum::<f64>()
                .sqrt();
            if step_norm <= options.parameter_tolerance * (x_norm + options.parameter_tolerance) {
                report.termination = Termination::ParameterTolerance;
                break;
            }
            for (i, n) in self.nodes.iter().enumerate() {
                candidate[i] = match var[i] {
                    Some(k) => {
                        let d = SVector::<f64, D>::from_column_slice(&rhs[k * D..(k + 1) * D]);
                        n.compose(&G::exp(&d))
                    }
                    None => *n,
                };
            }
            let new_cost = Self::cost_of(&candidate, &self.edges, &kernel);
            let rho = if predicted > 0.0 {
                (cost - new_cost) / predicted
            } else {
                f64::NEG_INFINITY
            };
            if new_cost.is_finite() && rho > MIN_RELATIVE_DECREASE {
                self.nodes.copy_from_slice(&candidate);
                report.successful_iterations += 1;
                tr.accept(rho);
                let old = cost;
                cost = new_cost;
                relinearize = true;
                if (old - new_cost).abs() <= options.function_tolerance * old {
                    report.termination = Termination::FunctionTolerance;
                    break;
                }
            } else if !tr.reject() {
                report.termination = Termination::NumericalFailure;
                break;
            }
        }
        report.final_cost = cost;
        report.total_time = t0.elapsed();
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn numeric_jacobians<G: PoseGraphGroup<D>, const D: usize>(
        nodes: &[G],
        e: &PoseGraphEdge<G, D>,
    ) {
        let (_, ji, jj) = PoseGraph::<G, D>::edge_jacobians(nodes, e);
        let h = 1e-6;
        for (node, analytic) in [(e.from, ji), (e.to, jj)] {
            for k in 0..D {
                let at = |s: f64| {
                    let mut n = nodes.to_vec();
                    let mut d = SVector::<f64, D>::zeros();
                    d[k] = s;
                    n[node] = nodes[node].compose(&G::exp(&d));
                    PoseGraph::<G, D>::residual(&n, e)
                };
                let numeric = (at(h) - at(-h)) / (2.0 * h);
                let col = analytic.column(k);
                assert!(
                    (numeric - col).norm() < 1e-5 * (1.0 + col.norm()),
                    "node {node} column {k}: numeric {numeric:?} analytic {col:?}"
                );
            }
        }
    }

    #[test]
    fn se3_and_sim3_edge_jacobians_match_numeric_differentiation() {
        let a = Se3::new(
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
            Vector3::new(1.0, 2.0, -0.5),
        );
        let b = Se3::new(
            UnitQuaternion::from_euler_angles(-0.3, 0.1, 0.6),
            Vector3::new(2.0, 1.5, 0.5),
        );
        // measurement close to the truth (small residual, as near an optimum)
        let z = a.inverse()
            * b
            * Se3::exp(&SVector::<f64, 6>::new(
                0.01, -0.02, 0.015, 0.01, 0.005, -0.01,
            ));
        let e = PoseGraphEdge {
            from: 0,
            to: 1,
            from_from_to: z,
            information: SMatrix::identity(),
        };
        numeric_jacobians::<Se3, 6>(&[a, b], &e);

        let sa = Sim3::new(a.rotation, a.translation, 1.3);
        let sb = Sim3::new(b.rotation, b.translation, 0.8);
        let zs = sa.inverse()
            * sb
            * Sim3::exp(&SVector::<f64, 7>::from_column_slice(&[
                0.01, -0.02, 0.01, 0.005, 0.01, -0.01, 0.02,
            ]));
        let es = PoseGraphEdge {
            from: 0,
            to: 1,
            from_from_to: zs,
            information: SMatrix::identity(),
        };
        numeric_jacobians::<Sim3, 7>(&[sa, sb], &es);
    }

    #[test]
    fn a_sim3_loop_with_scale_drift_is_corrected() {
        // Ground truth: 20 nodes on a circle. Odometry edges with a 1 % scale drift per edge,
        // one accurate loop edge. After optimisation, the loop is consistent.
        let n = 20;
        let truth: Vec<Sim3> = (0..n)
            .map(|i| {
                let a = i as f64 / n as f64 * std::f64::consts::TAU;
                Sim3::new(
                    UnitQuaternion::from_euler_angles(0.0, 0.0, a),
                    Vector3::new(5.0 * a.cos(), 5.0 * a.sin(), 0.0),
                    1.0,
                )
            })
            .collect();
        let mut g = Sim3PoseGraph::new();
        let mut pose = truth[0];
        g.add_node(pose);
        let drift = Sim3::new(UnitQuaternion::identity(), Vector3::zeros(), 1.01);
        for i in 1..n {
            let z = truth[i - 1].inverse() * truth[i];
            let measured = z * drift;
            pose = pose * measured;
            g.add_node(pose);
            g.add_edge(i - 1, i, measured, SMatrix::identity());
        }
        g.add_edge(
            0,
            n - 1,
            truth[0].inverse() * truth[n - 1],
            SMatrix::identity() * 100.0,
        );
        g.fixed[0] = true;
        let before = g.cost();
        let report = g.optimize(&PoseGraphOptions::default()).expect("solves");
        assert!(report.termination.is_converged(), "{report:?}");
        assert!(report.final_cost < 0.05 * before, "{report:?}");
        let end_error = (g.nodes[n - 1].translation - truth[n - 1].translation).norm();
        let start_error = (pose.translation - truth[n - 1].translation).norm();
        assert!(
            end_error < 0.2 * start_error,
            "{end_error} vs {start_error}"
        );
    }

    #[test]
    fn bad_edges_are_rejected() {
        let mut g = Se3PoseGraph::new();
        g.add_node(Se3::identity());
        g.add_edge(0, 3, Se3::identity(), SMatrix::identity());
        assert!(g.optimize(&PoseGraphOptions::default()).is_err());
        g.edges[0].to = 0;
        let e = g.validate().expect_err("self loop").to_string();
        assert!(e.contains("edge 0"), "{e}");
        g.add_node(Se3::identity());
        g.edges[0].to = 1;
        g.validate().expect("valid again");
        g.edges[0].information[(2, 2)] = -1.0;
        let e = g.validate().expect_err("indefinite").to_string();
        assert!(e.contains("positive semi-definite"), "{e}");
    }
}
