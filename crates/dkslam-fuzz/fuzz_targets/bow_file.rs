//! `cargo +nightly fuzz run bow_file --features libfuzzer`: [`dkslam_fuzz::bow_file`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::bow_file(data));
