//! `cargo +nightly fuzz run trajectory --features libfuzzer`: [`dkslam_fuzz::trajectory`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::trajectory(data));
