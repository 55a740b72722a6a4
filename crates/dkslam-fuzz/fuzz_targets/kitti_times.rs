//! `cargo +nightly fuzz run kitti_times --features libfuzzer`: [`dkslam_fuzz::kitti_times`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::kitti_times(data));
