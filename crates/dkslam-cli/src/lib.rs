//! The `dkslam` command line as a library: [`runner::run`] is the engine of `dkslam run`
//! (reads a dataset or renders a synthetic sequence, runs [`dkslam::Slam`] or
//! [`dkslam::AsyncSlam`] frame by frame, writes the trajectories, the map, per-frame timings
//! and a summary). `cargo xtask demo` and `cargo xtask eval kitti` call it in-process.
//!
//! The binary is `dkslam` (`cargo install --path crates/dkslam-cli`). Programs that embed the
//! SLAM use the [`dkslam`] facade crate directly; this crate adds the command line, its
//! options and `anyhow` errors.
//!
//! Depends on `dkslam`, `dkslam-geom`, `dkslam-data` (datasets, the synthetic renderer,
//! metrics), `dkslam-features`, `dkslam-map` and `dkslam-track` in the workspace; externally on
//! `clap`, `anyhow`, `ctrlc` (Ctrl-C stops a run cleanly), `image`, `serde_json`, `tracing` and
//! `tracing-subscriber`.
//!
//! From the shell:
//!
//! ```text
//! dkslam run --synthetic room-orbit --out out/run     # render and run a synthetic sequence
//! dkslam run --dataset kitti PATH --frames 200        # a dataset on disk (kitti, euroc, tum)
//! dkslam config defaults                              # every configuration field
//! ```
//!
//! The same engine in-process: three frames of the `static` synthetic preset (a camera that
//! does not move, so nothing is tracked), written into a temporary folder.
//!
//! ```
//! use dkslam_cli::runner::{run, RunOptions};
//!
//! let dir = tempfile::tempdir().unwrap();
//! let opts = RunOptions {
//!     synthetic: "static".into(),
//!     frames: Some(3),
//!     out: dir.path().join("run"),
//!     ..RunOptions::default()
//! };
//! let summary = run(&opts).unwrap();
//! assert_eq!(summary.json["frames"], 3);
//! assert!(!summary.interrupted);
//! for file in ["timings.csv", "trajectory_tum.txt", "map.dkmap", "summary.json"] {
//!     assert!(dir.path().join("run").join(file).is_file(), "{file}");
//! }
//! ```

mod outputs;
pub mod runner;
