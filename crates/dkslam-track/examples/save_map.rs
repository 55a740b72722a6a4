//! Tracks the first frames of a KITTI odometry sequence and saves the map (used to seed the map
//! loader's fuzz corpus with a map from a real run).
//!
//! ```text
//! cargo run --release -p dkslam-track --example save_map -- ../shared/data/kitti/06-first51 8 400 \
//!     crates/dkslam-map/fuzz/seeds/load_map/kitti06-real.dkmap
//! ```

use dkslam_data::{Dataset, KittiOdometry};
use dkslam_features::{ExtractorConfig, OrbExtractor};
use dkslam_track::{Mapper, Tracker, TrackerConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [dir, frames, keypoints, out] = args.as_slice() else {
        return Err("usage: save_map KITTI_SEQUENCE_DIR FRAMES KEYPOINTS OUTPUT".into());
    };
    let ds = KittiOdometry::open(dir)?;
    let ex = ExtractorConfig {
        levels: 8,
        max_keypoints: keypoints.parse()?,
        threads: 1,
        ..Default::default()
    };
    let pyramid = dkslam_track::pyramid_of(&ex);
    let mut orb = OrbExtractor::new(ex)?;
    let mut tracker = Tracker::new(TrackerConfig::default(), *ds.camera())?;
    let mut mapper = Mapper::new()?;
    for f in ds.frames().take(frames.parse()?) {
        let image = f.load_gray()?;
        let r = tracker.track_image(&mut mapper, &mut orb, &image, f.timestamp_ns, pyramid)?;
        println!("{} {:?}", f.index, r.state);
    }
    let map = mapper.map();
    map.check()?;
    map.save(out.as_ref())?;
    println!(
        "{out}: {} keyframes, {} landmarks, {} bytes",
        map.num_keyframes(),
        map.num_landmarks(),
        std::fs::metadata(out)?.len()
    );
    Ok(())
}
