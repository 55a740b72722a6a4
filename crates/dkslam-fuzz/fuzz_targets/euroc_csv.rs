//! `cargo +nightly fuzz run euroc_csv --features libfuzzer`: [`dkslam_fuzz::euroc_csv`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::euroc_csv(data));
