//! Writes the seed corpus of the map-loader fuzz target: small maps saved with
//! [`dkslam_map::Map::save`] (an empty map, one keyframe, synthetic maps with and without float
//! descriptors, a map with a BoW database, loop edges, lost frames and removed keyframes and
//! landmarks).
//!
//! ```text
//! cargo run -p dkslam-map --example fuzz_seeds -- crates/dkslam-fuzz/seeds/map_file
//! ```

use std::path::PathBuf;

use dkslam_map::synthetic::{synthetic_map, SyntheticMapSpec};
use dkslam_map::{KeyframeId, Map, MapBow};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: fuzz_seeds OUTPUT_DIR")?,
    );
    std::fs::create_dir_all(&dir)?;
    let small = |keyframes, landmarks, keypoints, dim, seed| SyntheticMapSpec {
        keyframes,
        landmarks,
        keypoints_per_keyframe: keypoints,
        descriptor_dim: dim,
        frames_per_keyframe: 1,
        max_track_length: 4,
        seed,
        ..Default::default()
    };
    let mut maps: Vec<(&str, Map)> = vec![
        ("empty", Map::new()),
        ("one-keyframe", synthetic_map(&small(1, 0, 5, 0, 1))?),
        ("three-keyframes", synthetic_map(&small(3, 12, 8, 0, 2))?),
        ("float-descriptors", synthetic_map(&small(3, 10, 6, 4, 3))?),
    ];
    // Removals, a loop edge, a lost frame and a BoW database.
    let mut m = synthetic_map(&small(5, 30, 10, 0, 4))?;
    let mut bow = MapBow::new(dkslam_bow::BowParams::default())?;
    let ids: Vec<KeyframeId> = m.keyframe_ids().collect();
    for &k in &ids {
        let d = m
            .keyframe(k)
            .ok_or("keyframe")?
            .binary_descriptors()
            .to_vec();
        let out = bow.add_image(&d);
        let v = bow.bow_vector(out.image).ok_or("bow vector")?.to_vec();
        m.set_keyframe_bow(k, out.image, v)?;
    }
    m.set_bow(Some(bow));
    m.add_loop_edge(ids[0], ids[4])?;
    m.remove_keyframe(ids[2])?;
    let first = m.landmark_ids().next();
    if let Some(l) = first {
        m.remove_landmark(l)?;
    }
    m.record_lost_frame(123);
    maps.push(("bow-loops-removals", m));
    for (name, map) in &maps {
        map.check()?;
        let path = dir.join(format!("{name}.dkmap"));
        map.save(&path)?;
        println!(
            "{} ({} bytes)",
            path.display(),
            std::fs::metadata(&path)?.len()
        );
    }
    Ok(())
}
