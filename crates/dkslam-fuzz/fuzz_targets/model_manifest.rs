//! `cargo +nightly fuzz run model_manifest --features libfuzzer`: [`dkslam_fuzz::model_manifest`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::model_manifest(data));
