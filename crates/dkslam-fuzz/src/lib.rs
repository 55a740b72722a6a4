//! Fuzz targets for every loader of dkslam: each function takes arbitrary bytes as the content
//! of one file and must never panic. Where a file loads, what it gives must be consistent: a
//! loaded map passes its invariant check and survives a save/load round trip unchanged, and so
//! do a BoW database and a configuration.
//!
//! The libFuzzer binaries (`fuzz_targets/`, feature `libfuzzer`) call these functions:
//!
//! ```text
//! cargo install cargo-fuzz
//! cd crates/dkslam-fuzz
//! cargo +nightly fuzz run map_file --features libfuzzer seeds/map_file -- -max_total_time=600
//! ```
//!
//! On stable, the replay test (`tests/replay.rs`) runs every target over its seed corpus
//! (`seeds/<target>/`, crashes found by fuzzing are kept there as regression inputs) and over
//! a few thousand deterministic mutations of it, in CI. `docs/fuzzing.md` reports the
//! executions per target and what was found.
//!
//! Depends on `dkslam` (the configuration), `dkslam-bow`, `dkslam-data` and `dkslam-map` in the
//! workspace, and on `libfuzzer-sys` with the feature.

use std::path::Path;

use dkslam_data::{calib, dataset::fuzzing as lists, trajectory, TrajectoryFormat};

/// The name every target's errors give the input.
fn input() -> &'static Path {
    Path::new("fuzz-input")
}

/// The map file loader ([`dkslam_map::Map::from_bytes`]): as a whole file, and as a payload
/// behind a valid header and checksum, with and without the BoW flag (so that mutations reach
/// the parser and the invariant check instead of stopping at the checksum).
pub fn map_file(data: &[u8]) {
    use dkslam_map::{fuzzing, Map};
    let loads = |bytes: &[u8]| {
        if let Ok(map) = Map::from_bytes(bytes, input()) {
            if let Err(e) = map.check() {
                panic!("a loaded map breaks an invariant: {e}");
            }
            let again = Map::from_bytes(&map.to_bytes(), input()).expect("a loaded map reloads");
            assert!(again == map, "round trip changed the map");
        }
    };
    loads(data);
    let payload = fuzzing::payload(data).unwrap_or(data);
    loads(&fuzzing::wrap(payload, false));
    loads(&fuzzing::wrap(payload, true));
    loads(&fuzzing::wrap(data, false));
}

/// The BoW database loader ([`dkslam_bow::BowDatabase::from_bytes`], 256-bit words).
pub fn bow_file(data: &[u8]) {
    use dkslam_bow::BowDatabase;
    if let Ok(db) = BowDatabase::<4>::from_bytes(data, input()) {
        let bytes = db.to_bytes();
        let again =
            BowDatabase::<4>::from_bytes(&bytes, input()).expect("a loaded database reloads");
        assert!(again.to_bytes() == bytes, "round trip changed the database");
    }
}

fn text(data: &[u8]) -> std::borrow::Cow<'_, str> {
    String::from_utf8_lossy(data)
}

/// The run configuration ([`dkslam::SlamConfig::from_toml`], versions 1 and 2).
pub fn slam_config(data: &[u8]) {
    if let Ok(c) = dkslam::SlamConfig::from_toml(&text(data), "fuzz-input") {
        let again = dkslam::SlamConfig::from_toml(&c.to_toml(), "again")
            .expect("a valid configuration's own TOML is valid");
        assert!(again == c, "round trip changed the configuration");
    }
}

/// An ORB-SLAM3 settings file ([`calib::parse_orbslam3_settings`]).
pub fn orbslam3_settings(data: &[u8]) {
    let _ = calib::parse_orbslam3_settings(&text(data), input());
}

/// A KITTI `calib.txt` ([`calib::parse_kitti_calib`]), for a KITTI-sized and a tiny image.
pub fn kitti_calib(data: &[u8]) {
    let t = text(data);
    let _ = calib::parse_kitti_calib(&t, input(), 1241, 376);
    let _ = calib::parse_kitti_calib(&t, input(), 1, 1);
}

/// A EuRoC `sensor.yaml` ([`calib::parse_euroc_sensor_yaml`]).
pub fn euroc_sensor_yaml(data: &[u8]) {
    let _ = calib::parse_euroc_sensor_yaml(&text(data), input());
}

/// A trajectory file in each format ([`trajectory::parse_trajectory`]).
pub fn trajectory(data: &[u8]) {
    let t = text(data);
    for f in [
        TrajectoryFormat::Tum,
        TrajectoryFormat::Kitti,
        TrajectoryFormat::Euroc,
    ] {
        let _ = trajectory::parse_trajectory(&t, input(), f);
    }
}

/// A KITTI `times.txt`; timestamps that load are strictly increasing.
pub fn kitti_times(data: &[u8]) {
    if let Ok(times) = lists::kitti_times(&text(data), input()) {
        assert!(
            times.windows(2).all(|w| w[0] < w[1]),
            "times not increasing"
        );
    }
}

/// A EuRoC `cam0/data.csv` (images looked up in a folder that does not exist).
pub fn euroc_csv(data: &[u8]) {
    let _ = lists::euroc_image_index(&text(data), input(), Path::new("fuzz-no-images"));
}

/// A TUM `rgb.txt` (images looked up in a folder that does not exist).
pub fn tum_list(data: &[u8]) {
    let _ = lists::tum_rgb_list(&text(data), input(), Path::new("fuzz-no-images"));
}

/// A fuzz target: the content of one file in, a panic when the loader misbehaves.
pub type Target = fn(&[u8]);

/// Every target, by name (the names of `fuzz_targets/` and `seeds/`).
pub const TARGETS: [(&str, Target); 10] = [
    ("map_file", map_file),
    ("bow_file", bow_file),
    ("slam_config", slam_config),
    ("orbslam3_settings", orbslam3_settings),
    ("kitti_calib", kitti_calib),
    ("euroc_sensor_yaml", euroc_sensor_yaml),
    ("trajectory", trajectory),
    ("kitti_times", kitti_times),
    ("euroc_csv", euroc_csv),
    ("tum_list", tum_list),
];
