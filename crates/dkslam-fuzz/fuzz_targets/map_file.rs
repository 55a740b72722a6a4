//! `cargo +nightly fuzz run map_file --features libfuzzer`: [`dkslam_fuzz::map_file`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::map_file(data));
