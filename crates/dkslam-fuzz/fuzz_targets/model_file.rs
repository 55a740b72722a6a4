//! `cargo +nightly fuzz run model_file --features libfuzzer`: [`dkslam_fuzz::model_file`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::model_file(data));
