//! `cargo +nightly fuzz run orbslam3_settings --features libfuzzer`: [`dkslam_fuzz::orbslam3_settings`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::orbslam3_settings(data));
