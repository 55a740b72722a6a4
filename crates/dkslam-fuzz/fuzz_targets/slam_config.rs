//! `cargo +nightly fuzz run slam_config --features libfuzzer`: [`dkslam_fuzz::slam_config`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::slam_config(data));
