//! `cargo +nightly fuzz run tum_list --features libfuzzer`: [`dkslam_fuzz::tum_list`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::tum_list(data));
