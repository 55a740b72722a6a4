//! kornia-rs's ORB and FAST on the given frames, in the JSON-line schema of
//! `xtask/peers/opencv_orb.py`: `kornia-peer --keypoints N --levels L --repeats R IMAGE...`.
//! Run with `RAYON_NUM_THREADS=1` for the one-thread comparison (kornia parallelises with rayon).

use std::time::Instant;

use kornia_image::{Image, ImageSize};
use kornia_imgproc::features::{FastDetector, OrbDetector};

fn timed<T>(repeats: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut out = f();
    let mut ms = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let t = Instant::now();
        out = f();
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[0], out)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut keypoints, mut levels, mut repeats, mut images) = (2000usize, 8usize, 20usize, vec![]);
    while let Some(a) = args.next() {
        let mut num = || args.next().and_then(|v| v.parse().ok()).expect("a number");
        match a.as_str() {
            "--keypoints" => keypoints = num(),
            "--levels" => levels = num(),
            "--repeats" => repeats = num(),
            _ => images.push(a),
        }
    }
    for path in images {
        let gray = image::open(&path).expect("an image").to_luma8();
        let (w, h) = (gray.width() as usize, gray.height() as usize);
        let size = ImageSize {
            width: w,
            height: h,
        };
        let img = Image::<u8, 1>::new(size, gray.into_raw()).expect("image size");
        let orb = OrbDetector {
            n_keypoints: keypoints,
            n_scales: levels,
            downscale: 1.2,
            ..OrbDetector::default()
        };
        let (med, min, f) = timed(repeats, || orb.detect_and_extract_u8(&img).expect("orb"));
        println!(
            "{{\"image\": \"{w}x{h}\", \"name\": \"kornia-imgproc 0.2 ORB {keypoints} keypoints, {levels} levels\", \"ms_median\": {med:.3}, \"ms_min\": {min:.3}, \"keypoints\": {}}}",
            f.len()
        );
        // kornia takes the threshold in [0, 1] of the u8 range.
        let fast = FastDetector::new(size, 20.0 / 255.0, 9, 1).expect("fast");
        let (med, min, c) = timed(repeats, || fast.detect_direct_u8(&img, 3));
        println!(
            "{{\"image\": \"{w}x{h}\", \"name\": \"kornia-imgproc 0.2 FAST-9 level 0, threshold 20\", \"ms_median\": {med:.3}, \"ms_min\": {min:.3}, \"keypoints\": {}}}",
            c.len()
        );
    }
}
