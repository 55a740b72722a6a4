//! Levenberg-Marquardt bundle adjustment with the Schur complement on the points.
//!
//! Each iteration linearises every observation (analytic Jacobians, IRLS weights of the robust
//! kernel), eliminates the 3x3 point blocks, factorises the reduced camera system with faer's
//! sparse Cholesky (pattern and symbolic analysis cached for the whole solve), back-substitutes
//! the point updates and accepts or rejects the step by the ratio of actual to predicted cost
//! decrease, adapting a Ceres-style trust region.
//!
//! Parallelism (rayon) is over observations, points, cameras and the reduced system's blocks;
//! every sum is taken in a fixed order, so results are bit-identical for any thread count.

use std::time::Instant;

use dkslam_geom::{Se3, Vector6};
use nalgebra::{Matrix2x3, Matrix3, SMatrix, SVector, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::{BaError, Result};
use crate::linear::BlockSystem;
use crate::options::{BaOptions, BaReport, Gauge, Termination, Timings};
use crate::problem::{reprojection_jacobians, BaProblem, Camera, Intrinsics, Observation};
use crate::trust_region::{gradient_stop, TrustRegion};

mod structure;
#[allow(unused_imports)]
pub use structure::*;

/// Minimum number of items per rayon task (keeps task overhead small on small problems).
const MIN_PAR_LEN: usize = 256;
/// Consecutive failed linear solves (not positive definite, non-finite) before giving up.
const MAX_CONSECUTIVE_SOLVE_FAILURES: usize = 20;
/// Two camera centres closer than this cannot define the scale of [`Gauge::FixFirstPoseAndScale`].
const MIN_SCALE_BASELINE: f64 = 1e-12;

/// Optimises `problem` in place and reports what happened.
///
/// Errors are returned for malformed input (indices out of range, non-finite values, invalid
/// options, a gauge that cannot be applied); numerical trouble during the solve is reported in
/// [`BaReport::termination`] with the parameters of the last accepted step left in place.
pub fn solve(problem: &mut BaProblem, options: &BaOptions) -> Result<BaReport> {
    options.validate()?;
    problem.validate()?;
    let run = |problem: &mut BaProblem| {
        let optimise_intrinsics = problem
            .cameras
            .iter()
            .any(|c| matches!(c.intrinsics, Intrinsics::Bal { .. }) && !c.intrinsics_fixed);
        if optimise_intrinsics {
            solve_impl::<9>(problem, options)
        } else {
            solve_impl::<6>(problem, options)
        }
    };
    if options.threads == 0 {
        run(problem)
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(options.threads)
            .build()
            .map_err(|e| BaError::InvalidOptions {
                field: "threads",
                reason: format!("cannot start {} threads: {e}", options.threads),
            })?;
        pool.install(|| run(problem))
    }
}

/// The linearisation of one observation.
#[derive(Clone, Copy)]
struct Lin<const CD: usize> {
    residual: Vector2<f64>,
    jc: SMatrix<f64, 2, CD>,
    jp: Matrix2x3<f64>,
    /// information * rho'(s)
    weight: f64,
    valid: bool,
}

impl<const CD: usize> Lin<CD> {
    fn invalid() -> Self {
        Self {
            residual: Vector2::zeros(),
            jc: SMatrix::zeros(),
            jp: Matrix2x3::zeros(),
            weight: 0.0,
            valid: false,
        }
    }
}

/// Compressed lists `items[offsets[k]..offsets[k + 1]]`.
struct Groups {
    offsets: Vec<usize>,
    items: Vec<usize>,
}

impl Groups {
    fn new(n: usize, pairs: impl Iterator<Item = (usize, usize)> + Clone) -> Self {
        let mut counts = vec![0usize; n + 1];
        for (g, _) in pairs.clone() {
            counts[g + 1] += 1;
        }
        for k in 0..n {
            counts[k + 1] += counts[k];
        }
        let mut fill = counts.clone();
        let mut items = vec![0; counts[n]];
        for (g, item) in pairs {
            items[fill[g]] = item;
            fill[g] += 1;
        }
        Self {
            offsets: counts,
            items,
        }
    }

    fn get(&self, g: usize) -> &[usize] {
        &self.items[self.offsets[g]..self.offsets[g + 1]]
    }
}

/// The distance between the centres of cameras 0 and 1, the baseline a scale gauge holds;
/// `None` when it is too short (or not a number) to define the scale.
fn first_baseline(problem: &BaProblem) -> Option<f64> {
    let d = (problem.cameras[1].center_in_world() - problem.cameras[0].center_in_world()).norm();
    (d > MIN_SCALE_BASELINE).then_some(d)
}

fn clamp_diag<const N: usize>(
    m: &SMatrix<f64, N, N>,
    lambda: f64,
    o: &BaOptions,
) -> SMatrix<f64, N, N> {
    let mut out = *m;
    for d in 0..N {
        out[(d, d)] += lambda * m[(d, d)].clamp(o.min_diagonal, o.max_diagonal);
    }
    out
}

/// Residuals, Jacobians (locked camera dimensions zeroed), IRLS weights and the
/// camera-point blocks `W = Jc^T w Jp`, in one pass over the observations.
fn linearize<const CD: usize>(
    problem: &BaProblem,
    st: &Structure,
    kernel: &crate::RobustKernel,
    lin: &mut [Lin<CD>],
    w_obs: &mut [SMatrix<f64, CD, 3>],
) {
    lin.par_iter_mut()
        .with_min_len(MIN_PAR_LEN)
        .zip(w_obs.par_iter_mut())
        .zip(st.obs.par_iter())
        .for_each(|((l, w), o)| {
            let cam = &problem.cameras[o.camera.0];
            let pt = &problem.points[o.point.0].point_in_world;
            match reprojection_jacobians(cam, pt, &o.pixel) {
                Some(j) => {
                    let chi2 = o.information * j.residual.norm_squared();
                    let mut jc: SMatrix<f64, 2, CD> =
                        j.camera.fixed_view::<2, CD>(0, 0).into_owned();
                    if let Some(c) = st.cam_var[o.camera.0] {
                        for d in 0..CD {
                            if st.locked[c][d] {
                                jc.column_mut(d).fill(0.0);
                            }
                        }
                    }
                    let weight = o.information * kernel.weight(chi2);
                    *w = jc.transpose() * (j.point * weight);
                    *l = Lin {
                        residual: j.residual,
                        jc,
                        jp: j.point,
                        weight,
                        valid: true,
                    };
                }
                None => {
                    *l = Lin::invalid();
                    *w = SMatrix::zeros();
                }
            }
        });
}

/// Robust cost and per-observation validity at the given parameters.
fn evaluate(
    cameras: &[Camera],
    points: &[Vector3<f64>],
    obs: &[Observation],
    kernel: &crate::RobustKernel,
    cost_terms: &mut [f64],
    valid: &mut [bool],
) -> f64 {
    cost_terms
        .par_iter_mut()
        .with_min_len(MIN_PAR_LEN)
        .zip(valid.par_iter_mut())
        .zip(obs.par_iter())
        .for_each(|((c, v), o)| {
            match crate::problem::reprojection_residual(
                &cameras[o.camera.0],
                &points[o.point.0],
                &o.pixel,
            ) {
                Some(r) => {
                    *c = 0.5 * kernel.rho(o.information * r.norm_squared());
                    *v = true;
                }
                None => {
                    *c = 0.0;
                    *v = false;
                }
            }
        });
    cost_terms.iter().sum()
}

fn solve_impl<const CD: usize>(problem: &mut BaProblem, options: &BaOptions) -> Result<BaReport> {
    let t_start = Instant::now();
    let mut timings = Timings::default();
    let mut pose_fixed: Vec<bool> = problem.cameras.iter().map(|c| c.pose_fixed).collect();
    let scale_anchor = apply_gauge(problem, options.gauge, &mut pose_fixed)?;
    let st = build_structure::<CD>(problem, &pose_fixed);
    let n_obs = problem.observations.len();
    let n_cams = st.var_cams.len();
    let n_pts = st.var_pts.len();
    let kernel = options.kernel;

    let mut lin = vec![Lin::<CD>::invalid(); n_obs];
    let mut cost_terms = vec![0.0; n_obs];
    let mut valid = vec![false; n_obs];
    let points_now: Vec<Vector3<f64>> = problem.points.iter().map(|p| p.point_in_world).collect();
    let initial_cost = evaluate(
        &problem.cameras,
        &points_now,
        &st.obs,
        &kernel,
        &mut cost_terms,
        &mut valid,
    );
    let mut report = BaReport {
        initial_cost,
        final_cost: initial_cost,
        iterations: 0,
        successful_iterations: 0,
        termination: Termination::NoVariables,
        invalid_observations: valid.iter().filter(|v| !**v).count(),
        outliers: Vec::new(),
        reduced_dimension: n_cams * CD,
        supernodal: false,
        timings,
    };
    if !initial_cost.is_finite() {
        report.termination = Termination::NumericalFailure;
        report.timings.total = t_start.elapsed();
        return Ok(report);
    }
    if n_cams == 0 && n_pts == 0 {
        finish(problem, options, &mut report, t_start);
        return Ok(report);
    }
    let mut system = if n_cams > 0 {
        let s = BlockSystem::new(n_cams, CD, &st.blocks, options.linear_solver)?;
        report.supernodal = s.is_supernodal();
        Some(s)
    } else {
        None
    };
    timings.setup = t_start.elapsed();

    let mut u_blocks = vec![SMatrix::<f64, CD, CD>::zeros(); n_cams];
    let mut g_c = vec![SVector::<f64, CD>::zeros(); n_cams];
    let mut v_blocks = vec![Matrix3::<f64>::zeros(); n_pts];
    let mut g_p = vec![Vector3::<f64>::zeros(); n_pts];
    let mut w_obs = vec![SMatrix::<f64, CD, 3>::zeros(); n_obs];
    let mut y_obs = vec![SMatrix::<f64, CD, 3>::zeros(); n_obs];
    let mut v_inv = vec![Matrix3::<f64>::zeros(); n_pts];
    let mut block_values = vec![0.0; st.blocks.len() * CD * CD];
    let mut rhs = vec![0.0; n_cams * CD];
    let mut dp = vec![Vector3::<f64>::zeros(); n_pts];
    let mut cand_cams = problem.cameras.clone();
    let mut cand_pts = points_now.clone();
    let mut cand_valid = vec![false; n_obs];

    let mut tr = TrustRegion::new(options);
    let mut cost = initial_cost;
    let mut relinearize = true;
    let mut consecutive_failures = 0;
    report.termination = Termination::MaxIterations;
    let obs = &st.obs;

    while report.iterations < options.max_iterations {
        if relinearize {
            let t = Instant::now();
            linearize::<CD>(problem, &st, &kernel, &mut lin, &mut w_obs);
            u_blocks
                .par_iter_mut()
                .zip(g_c.par_iter_mut())
                .enumerate()
                .for_each(|(c, (u, g))| {
                    let mut uu = SMatrix::<f64, CD, CD>::zeros();
                    let mut gg = SVector::<f64, CD>::zeros();
                    for &k in st.obs_of_cam.get(c) {
                        let l = &lin[k];
                        if l.valid {
                            let jtw = l.jc.transpose() * l.weight;
                            uu += jtw * l.jc;
                            gg += jtw * l.residual;
                        }
                    }
                    for d in 0..CD {
                        if st.locked[c][d] {
                            uu[(d, d)] = 1.0;
                        }
                    }
                    *u = uu;
                    *g = gg;
                });
            v_blocks
                .par_iter_mut()
                .zip(g_p.par_iter_mut())
                .enumerate()
                .for_each(|(p, (v, g))| {
                    let mut vv = Matrix3::zeros();
                    let mut gg = Vector3::zeros();
                    for l in &lin[st.point_offsets[p]..st.point_offsets[p + 1]] {
                        if l.valid {
                            let jtw = l.jp.transpose() * l.weight;
                            vv += jtw * l.jp;
                            gg += jtw * l.residual;
                        }
                    }
                    *v = vv;
                    *g = gg;
                });
            timings.linearize += t.elapsed();
            relinearize = false;
            let gradient = g_c
                .iter()
                .flat_map(|g| g.iter())
                .chain(g_p.iter().flat_map(|g| g.iter()));
            if let Some(stop) = gradient_stop(gradient, options.gradient_tolerance) {
                report.termination = stop;
                break;
            }
        }
        report.iterations += 1;
        let lambda = 1.0 / tr.radius();

        // Schur complement: invert each damped point block and form Y = W V^-1 for its
        // observations (parallel over points), then each block of the reduced camera system
        // sums its -Y W^T terms (parallel over blocks, fixed order within a block).
        let t = Instant::now();
        let point_ok = v_inv
            .par_iter_mut()
            .zip(v_blocks.par_iter())
            .map(
                |(vi, v)| match clamp_diag(v, lambda, options).try_inverse() {
                    Some(inv) if inv.iter().all(|x| x.is_finite()) => {
                        *vi = inv;
                        true
                    }
                    _ => false,
                },
            )
            .reduce(|| true, |a, b| a && b);
        let mut solved = point_ok;
        if point_ok {
            let n_var_obs = st.point_offsets[n_pts];
            // variable points' observations come first (point-major order)
            y_obs[..n_var_obs]
                .par_iter_mut()
                .with_min_len(MIN_PAR_LEN)
                .zip(w_obs[..n_var_obs].par_iter())
                .zip(obs[..n_var_obs].par_iter())
                .for_each(|((y, w), o)| {
                    if let Some(p) = st.pt_var[o.point.0] {
                        *y = w * v_inv[p];
                    }
                });
            if let Some(system) = system.as_mut() {
                block_values
                    .par_chunks_mut(CD * CD)
                    .zip(st.blocks.par_iter())
                    .enumerate()
                    .for_each(|(slot, (out, &(i, j)))| {
                        let mut m = if i == j {
                            clamp_diag(&u_blocks[i], lambda, options)
                        } else {
                            SMatrix::<f64, CD, CD>::zeros()
                        };
                        for t in &st.terms[st.term_offsets[slot]..st.term_offsets[slot + 1]] {
                            m -= y_obs[t.a as usize] * w_obs[t.b as usize].transpose();
                        }
                        out.copy_from_slice(m.as_slice());
                    });
                let pt_var = &st.pt_var;
                rhs.par_chunks_mut(CD).enumerate().for_each(|(c, out)| {
                    let mut b = -g_c[c];
                    for &k in st.obs_of_cam.get(c) {
                        if let Some(p) = pt_var[obs[k].point.0] {
                            b += y_obs[k] * g_p[p];
                        }
                    }
                    out.copy_from_slice(b.as_slice());
                });
                timings.schur += t.elapsed();
                let t = Instant::now();
                system.assemble(&block_values);
                solved = system.factorize_and_solve(&mut rhs);
                timings.factorize += t.elapsed();
            } else {
                timings.schur += t.elapsed();
            }
        } else {
            timings.schur += t.elapsed();
        }
        if !solved {
            consecutive_failures += 1;
            if consecutive_failures >= MAX_CONSECUTIVE_SOLVE_FAILURES || !tr.reject() {
                report.termination = Termination::NumericalFailure;
                break;
            }
            continue;
        }
        consecutive_failures = 0;

        // Back-substitution and the model's predicted decrease.
        let t = Instant::now();
        let dc: &[f64] = &rhs;
        let cam_var = &st.cam_var;
        dp.par_iter_mut().enumerate().for_each(|(p, d)| {
            let mut b = -g_p[p];
            for k in st.point_offsets[p]..st.point_offsets[p + 1] {
                if let Some(c) = cam_var[obs[k].camera.0] {
                    let dcc = SVector::<f64, CD>::from_column_slice(&dc[c * CD..(c + 1) * CD]);
                    b -= w_obs[k].transpose() * dcc;
                }
            }
            *d = v_inv[p] * b;
        });
        let pt_var = &st.pt_var;
        let model_decrease: f64 = {
            let terms: Vec<f64> = lin
                .par_iter()
                .with_min_len(MIN_PAR_LEN)
                .zip(obs.par_iter())
                .map(|(l, o)| {
                    if !l.valid {
                        return 0.0;
                    }
                    let mut jdx = Vector2::zeros();
                    if let Some(c) = cam_var[o.camera.0] {
                        let dcc = SVector::<f64, CD>::from_column_slice(&dc[c * CD..(c + 1) * CD]);
                        jdx += l.jc * dcc;
                    }
                    if let Some(p) = pt_var[o.point.0] {
                        jdx += l.jp * dp[p];
                    }
                    -(l.weight * (l.residual.dot(&jdx) + 0.5 * jdx.norm_squared()))
                })
                .collect();
            terms.iter().sum()
        };
        let step_norm = (dc.iter().map(|v| v * v).sum::<f64>()
            + dp.iter().map(|v| v.norm_squared()).sum::<f64>())
        .sqrt();
        let x_norm = (problem
            .cameras
            .iter()
            .map(|c| c.cam_from_world.translation.norm_squared())
            .sum::<f64>()
            + points_norm2(problem))
        .sqrt();
        timings.back_substitute += t.elapsed();

        if step_norm <= options.parameter_tolerance * (x_norm + options.parameter_tolerance) {
            report.termination = Termination::ParameterTolerance;
            break;
        }

        // Candidate.
        let t = Instant::now();
        cand_cams.copy_from_slice(&problem.cameras);
        for (c, &ci) in st.var_cams.iter().enumerate() {
            let d = &dc[c * CD..(c + 1) * CD];
            let cam = &mut cand_cams[ci];
            let xi = Vector6::from_column_slice(&d[..6]);
            cam.cam_from_world = Se3::exp(&xi) * problem.cameras[ci].cam_from_world;
            if CD == 9 {
                cam.intrinsics = problem.cameras[ci].intrinsics.plus(&[d[6], d[7], d[8]]);
            }
        }
        for (i, p) in problem.points.iter().enumerate() {
            cand_pts[i] = match st.pt_var[i] {
                Some(v) => p.point_in_world + dp[v],
                None => p.point_in_world,
            };
        }
        if let Some((a, b, d0)) = scale_anchor {
            normalise_scale(&mut cand_cams, &mut cand_pts, a, b, d0);
        }
        let new_cost = evaluate(
            &cand_cams,
            &cand_pts,
            &st.obs,
            &kernel,
            &mut cost_terms,
            &mut cand_valid,
        );
        timings.evaluate += t.elapsed();
        let lost_observation = valid.iter().zip(&cand_valid).any(|(v, c)| *v && !*c);
        let actual = cost - new_cost;
        let rho = if model_decrease > 0.0 {
            actual / model_decrease
        } else {
            f64::NEG_INFINITY
        };
        if new_cost.is_finite() && !lost_observation && rho > options.min_relative_decrease {
            problem.cameras.copy_from_slice(&cand_cams);
            for (p, c) in problem.points.iter_mut().zip(&cand_pts) {
                p.point_in_world = *c;
            }
            std::mem::swap(&mut valid, &mut cand_valid);
            report.successful_iterations += 1;
            tr.accept(rho);
            let old = cost;
            cost = new_cost;
            relinearize = true;
            if actual.abs() <= options.function_tolerance * old {
                report.termination = Termination::FunctionTolerance;
                break;
            }
        } else if !tr.reject() {
            report.termination = Termination::NumericalFailure;
            break;
        }
    }
    report.timings = timings;
    finish(problem, options, &mut report, t_start);
    Ok(report)
}

fn points_norm2(problem: &BaProblem) -> f64 {
    problem
        .points
        .iter()
        .map(|p| p.point_in_world.norm_squared())
        .sum()
}

fn normalise_scale(cams: &mut [Camera], pts: &mut [Vector3<f64>], a: usize, b: usize, d0: f64) {
    let ca = cams[a].center_in_world();
    let d = (cams[b].center_in_world() - ca).norm();
    if d.is_nan() || d <= MIN_SCALE_BASELINE {
        return;
    }
    let s = d0 / d;
    for p in pts.iter_mut() {
        *p = ca + (*p - ca) * s;
    }
    for (i, c) in cams.iter_mut().enumerate() {
        if i == a {
            continue;
        }
        let center = ca + (c.center_in_world() - ca) * s;
        let r = c.cam_from_world.rotation;
        c.cam_from_world.translation = -(r * center);
    }
}

/// Final cost, outliers and timing.
fn finish(problem: &BaProblem, options: &BaOptions, report: &mut BaReport, t_start: Instant) {
    let kernel = options.kernel;
    let mut cost = 0.0;
    let mut invalid = 0;
    let mut outliers = Vec::new();
    for (k, o) in problem.observations.iter().enumerate() {
        match crate::problem::reprojection_residual(
            &problem.cameras[o.camera.0],
            &problem.points[o.point.0].point_in_world,
            &o.pixel,
        ) {
            Some(r) => {
                let chi2 = o.information * r.norm_squared();
                cost += 0.5 * kernel.rho(chi2);
                if options.outlier_chi2.is_some_and(|t| chi2 > t) {
                    outliers.push(k);
                }
            }
            None => {
                invalid += 1;
            }
        }
    }
    report.final_cost = cost;
    report.invalid_observations = invalid;
    report.outliers = outliers;
    report.timings.total = t_start.elapsed();
}
