//! The `dkslam` command line as a library: [`runner::run`] is the engine of `dkslam run`
//! (reads a dataset or renders a synthetic sequence, runs [`dkslam::Slam`] or
//! [`dkslam::AsyncSlam`] frame by frame, writes the trajectories, the map, per-frame timings
//! and a summary). `cargo xtask demo` and `cargo xtask eval kitti` call it in-process.
//!
//! The binary is `dkslam` (`cargo install --path crates/dkslam-cli`). Programs that embed the
//! SLAM use the [`dkslam`] facade crate directly; this crate adds the command line, its
//! options and `anyhow` errors.

pub mod runner;
