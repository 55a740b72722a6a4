//! `cargo +nightly fuzz run kitti_calib --features libfuzzer`: [`dkslam_fuzz::kitti_calib`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::kitti_calib(data));
