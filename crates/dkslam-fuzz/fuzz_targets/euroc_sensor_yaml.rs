//! `cargo +nightly fuzz run euroc_sensor_yaml --features libfuzzer`: [`dkslam_fuzz::euroc_sensor_yaml`] on libFuzzer's inputs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| dkslam_fuzz::euroc_sensor_yaml(data));
