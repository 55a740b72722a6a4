//! Sparse bundle adjustment for dkslam, usable on its own: the solver behind local and global
//! BA, the tracker's pose refinement, the loop closer's two-view Sim(3) and the essential-graph
//! optimisation. It knows nothing of keyframes; `dkslam-map` turns a part of the map into a
//! [`BaProblem`] and writes the solution back.
//!
//! Depends on `dkslam-base` and `dkslam-geom` in the workspace; externally on `nalgebra`,
//! `faer` (the sparse Cholesky), `rayon` and `thiserror`. The crate's
//! [README](https://github.com/dkslam/dkslam/blob/main/crates/dkslam-ba/README.md)
//! (`crates/dkslam-ba/README.md`) gives an overview, a BAL example and the comparison with
//! Ceres.
//!
//! - [`solve`]: Levenberg-Marquardt over a [`BaProblem`] (cameras with `cam_from_world` poses,
//!   points in the world frame, pixel observations) with the Schur complement on the points and
//!   faer's sparse Cholesky of the reduced camera system, its symbolic analysis computed once per
//!   problem structure. Robust kernels ([`RobustKernel`]), chi-square outlier marking, gauge
//!   handling ([`Gauge`]), a [`BaReport`] with the termination reason and per-phase timings.
//!   Local BA is a problem whose neighbouring keyframes are marked fixed; global BA fixes the
//!   gauge with [`Gauge::FixFirstPose`] or [`Gauge::FixFirstPoseAndScale`];
//!   [`Gauge::AsMarkedHoldScale`] keeps the marks and holds the scale only when they leave it
//!   free (a monocular local BA with only the first keyframe fixed).
//! - [`optimize_pose`]: the tracker's pose-only 3D-2D refinement with ORB-SLAM-style outlier
//!   rounds.
//! - [`PoseGraph`]: SE(3) and Sim(3) pose-graph optimisation (the essential graph after a loop).
//! - [`io`]: BAL problem files (read and write) and g2o / GTSAM pose graphs (read).
//! - [`synthetic`]: seeded synthetic problems for tests and benchmarks.
//!
//! Conventions: translation-first tangents `[rho, phi]` (`[rho, phi, sigma]` for Sim(3)), left
//! perturbations of `cam_from_world`, pixels in pixels, costs `0.5 * sum rho(r^T Omega r)`.
//! Results are bit-identical for any number of threads.
//!
//! ```
//! use dkslam_ba::{solve, synthetic, BaOptions, Gauge};
//!
//! // 8 cameras on a line, 300 points, 1 px noise, perturbed start.
//! let spec = synthetic::SyntheticSpec { cameras: 8, points: 300, ..Default::default() };
//! let mut generated = synthetic::generate(&spec);
//! let options = BaOptions { gauge: Gauge::FixFirstPoseAndScale, ..Default::default() };
//! let report = solve(&mut generated.problem, &options).unwrap();
//! assert!(report.is_usable());
//! assert!(report.termination.is_converged());
//! assert!(report.final_cost < 0.5 * report.initial_cost);
//! ```

mod error;
pub mod io;
mod kernel;
mod linear;
mod options;
mod pose_graph;
mod pose_only;
mod problem;
mod sim3_pair;
mod solver;
pub mod synthetic;
mod trust_region;

pub use error::{BaError, Result};
pub use kernel::RobustKernel;
pub use options::{BaOptions, BaReport, Gauge, LinearSolver, Termination, Timings, CHI2_2DOF_95};
pub use pose_graph::{
    PoseGraph, PoseGraphEdge, PoseGraphGroup, PoseGraphOptions, PoseGraphReport, Se3PoseGraph,
    Sim3PoseGraph,
};
pub use pose_only::{optimize_pose, PoseMatch, PoseOnlyOptions, PoseOnlyReport, MIN_POSE_MATCHES};
pub use problem::{
    project, reprojection_jacobians, reprojection_residual, BaProblem, Camera, CameraIndex,
    Intrinsics, Observation, ObservationIndex, Point, PointIndex, ReprojectionJacobians,
    MIN_PROJECTION_DEPTH,
};
pub use sim3_pair::{optimize_sim3, Sim3Match, Sim3Options, Sim3Report};
pub use solver::solve;
