//! Synthetic image sequences with exact ground truth: a city block world and a room, rendered
//! photo-like (procedural textures, lighting, exposure changes, vignetting, sensor noise, motion
//! blur) through the `dkslam-geom` pinhole camera, written in the KITTI and EuRoC layouts so the
//! dataset readers load them, with a loop ground-truth file.
//!
//! # Example
//!
//! ```
//! use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
//!
//! let spec = SequenceSpec { frames: Some(3), width: 80, height: 60, texture_size: 64, ..SequenceSpec::new(Preset::CityLoop) };
//! let seq = Sequence::new(&spec).unwrap();
//! let textures = seq.textures();
//! let mut renderer = seq.renderer(&textures);
//! let img = seq.render_frame(&mut renderer, 0);
//! assert_eq!(img.dimensions(), (80, 60));
//! assert_eq!(seq.ground_truth().len(), 3);
//! ```

pub mod paths;
pub mod render;
pub mod rng;
pub mod scene;
pub mod texture;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use dkslam_geom::{Distortion, PinholeCamera, Se3};
use image::GrayImage;
use nalgebra::Vector3;

pub use render::{Effects, Renderer};
pub use scene::{Face, Scene};
pub use texture::{Material, Texture, TextureSet};

use crate::{write_atomic, DataError, Result, Trajectory, TrajectoryFormat};

/// Version of the synthetic generator; bump when the same seed would give different images.
pub const SYNTH_VERSION: u32 = 1;
/// Frames of one full room orbit (the `room-orbit` default returns to its start).
pub const ROOM_ORBIT_FRAMES: usize = 300;
/// Timestamp of frame 0 in the EuRoC layout, ns.
pub const START_NS: i64 = 1_600_000_000_000_000_000;

/// The sequences the generator knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Preset {
    /// A car drives around a city block twice (2 x 200 m at 1 m/frame, 10 Hz).
    CityLoop,
    /// 6-DoF handheld/drone motion in a room, returning to the start (20 Hz).
    RoomOrbit,
    /// The camera only rotates (no parallax): initialisation must refuse.
    PureRotation,
    /// The camera does not move: initialisation must refuse.
    Static,
    /// Forward motion down a corridor with textureless walls.
    TexturelessCorridor,
    /// Room motion with a sudden exposure jump.
    ExposureJump,
    /// Fast car motion (3 m/frame) with motion blur.
    FastMotion,
}

impl Preset {
    /// All presets.
    pub const ALL: [Preset; 7] = [
        Preset::CityLoop,
        Preset::RoomOrbit,
        Preset::PureRotation,
        Preset::Static,
        Preset::TexturelessCorridor,
        Preset::ExposureJump,
        Preset::FastMotion,
    ];

    /// The preset's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::CityLoop => "city-loop",
            Preset::RoomOrbit => "room-orbit",
            Preset::PureRotation => "pure-rotation",
            Preset::Static => "static",
            Preset::TexturelessCorridor => "textureless-corridor",
            Preset::ExposureJump => "exposure-jump",
            Preset::FastMotion => "fast-motion",
        }
    }

    /// Default number of frames.
    pub fn default_frames(self) -> usize {
        match self {
            Preset::CityLoop => 400,
            Preset::RoomOrbit => ROOM_ORBIT_FRAMES,
            Preset::PureRotation => 60,
            Preset::Static => 30,
            Preset::TexturelessCorridor => 80,
            Preset::ExposureJump => 80,
            Preset::FastMotion => 60,
        }
    }

    /// Frame period, ns (10 Hz for car runs, 20 Hz for handheld/drone runs).
    pub fn frame_period_ns(self) -> i64 {
        match self {
            Preset::CityLoop | Preset::PureRotation | Preset::Static | Preset::FastMotion => {
                100_000_000
            }
            _ => 50_000_000,
        }
    }
}

impl FromStr for Preset {
    type Err = DataError;
    fn from_str(s: &str) -> Result<Self> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                DataError::Invalid(format!(
                    "unknown preset '{s}': expected one of {}",
                    Preset::ALL.map(Preset::name).join(", ")
                ))
            })
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceSpec {
    /// The sequence.
    pub preset: Preset,
    /// Seed of every random choice (scene layout, textures, path wander, noise).
    pub seed: u64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length in pixels; `None`: `0.78 * width` (about 65 degrees horizontal).
    pub focal_px: Option<f64>,
    /// Number of frames; `None`: the preset's default divided by `speed`. Paths keep their
    /// speed, so fewer frames cover a shorter stretch.
    pub frames: Option<usize>,
    /// Multiplier of the preset's speed (metres or radians per frame); 2 covers the same path in
    /// half the frames.
    pub speed: f64,
    /// Side of each texture tile in texels (a power of two).
    pub texture_size: usize,
    /// Sensor noise standard deviation, gray levels.
    pub noise_sigma: f32,
    /// Vignetting strength (0 = none).
    pub vignetting: f32,
}

/// Default image size (VGA).
pub const DEFAULT_SIZE: (u32, u32) = (640, 480);
/// The KITTI-like preset size and intrinsics (KITTI odometry camera 0).
pub const KITTI_SIZE: (u32, u32) = (1226, 370);
/// KITTI camera 0 intrinsics `(f, cx, cy)`.
pub const KITTI_INTRINSICS: (f64, f64, f64) = (707.0912, 601.8873, 183.1104);

impl SequenceSpec {
    /// The defaults for a preset: 640x480, seed 1, 512-texel textures, noise 1.5, vignetting 0.25.
    pub fn new(preset: Preset) -> Self {
        Self {
            preset,
            seed: 1,
            width: DEFAULT_SIZE.0,
            height: DEFAULT_SIZE.1,
            focal_px: None,
            frames: None,
            speed: 1.0,
            texture_size: 512,
            noise_sigma: 1.5,
            vignetting: 0.25,
        }
    }

    /// The KITTI-like variant: 1226x370 with KITTI's intrinsics.
    pub fn kitti_like(mut self) -> Self {
        self.width = KITTI_SIZE.0;
        self.height = KITTI_SIZE.1;
        self.focal_px = Some(KITTI_INTRINSICS.0);
        self
    }

    /// The camera of this spec.
    ///
    /// # Errors
    /// [`DataError::Invalid`] for a zero size or a non-positive focal length.
    pub fn camera(&self) -> Result<PinholeCamera> {
        if self.width < 8 || self.height < 8 {
            return Err(DataError::Invalid(format!(
                "image size {}x{} is too small (at least 8x8)",
                self.width, self.height
            )));
        }
        let is_kitti =
            (self.width, self.height) == KITTI_SIZE && self.focal_px == Some(KITTI_INTRINSICS.0);
        let f = self.focal_px.unwrap_or(0.78 * self.width as f64);
        let (cx, cy) = if is_kitti {
            (KITTI_INTRINSICS.1, KITTI_INTRINSICS.2)
        } else {
            (
                (self.width as f64 - 1.0) / 2.0,
                (self.height as f64 - 1.0) / 2.0,
            )
        };
        PinholeCamera::new(f, f, cx, cy, self.width, self.height, Distortion::None)
            .map_err(|e| DataError::Invalid(format!("synthetic camera: {e}")))
    }
}

/// Which scene a preset uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum World {
    City,
    Room,
    Corridor,
}

/// How loop ground truth is defined for a sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopCriteria {
    /// Camera centres closer than this, metres.
    pub radius_m: f64,
    /// Optical axes closer than this angle, radians (the views overlap).
    pub max_angle_rad: f64,
    /// The reference must be at least this many frames older than the query.
    pub min_gap_frames: usize,
}

/// A generated sequence: scene, camera, poses and per-frame effects.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// What it was made from.
    pub spec: SequenceSpec,
    /// The camera.
    pub camera: PinholeCamera,
    /// The scene.
    pub scene: Scene,
    /// `world_from_cam` of every frame.
    pub poses: Vec<Se3>,
    /// Camera effects of every frame.
    pub effects: Vec<Effects>,
    /// Timestamps, ns from [`START_NS`].
    pub timestamps_ns: Vec<i64>,
    /// Loop ground-truth criteria.
    pub loops: LoopCriteria,
}

impl Sequence {
    /// Builds the scene and the camera path of a spec.
    ///
    /// # Errors
    /// [`DataError::Invalid`] for a bad size or zero frames.
    pub fn new(spec: &SequenceSpec) -> Result<Self> {
        let camera = spec.camera()?;
        if !(spec.speed > 0.0 && spec.speed.is_finite()) {
            return Err(DataError::Invalid(format!(
                "speed must be a positive number, got {}",
                spec.speed
            )));
        }
        let speed = spec.speed;
        let frames = spec
            .frames
            .unwrap_or_else(|| (spec.preset.default_frames() as f64 / speed).round() as usize);
        if frames == 0 {
            return Err(DataError::Invalid(
                "a sequence needs at least one frame".into(),
            ));
        }
        let seed = spec.seed;
        let block = scene::Block::city_default();
        let (world, poses) = match spec.preset {
            Preset::CityLoop => (World::City, paths::city_drive(&block, frames, speed, seed)),
            Preset::FastMotion => (
                World::City,
                paths::city_drive(&block, frames, 3.0 * speed, seed),
            ),
            Preset::PureRotation => (
                World::City,
                paths::pure_rotation(
                    Vector3::zeros(),
                    Vector3::z(),
                    frames,
                    (Preset::PureRotation.default_frames() as f64 / speed).max(1.0) as usize,
                    0.35,
                ),
            ),
            Preset::Static => (
                World::City,
                paths::stationary(
                    paths::look_along(Vector3::zeros(), Vector3::z(), 0.0),
                    frames,
                ),
            ),
            Preset::RoomOrbit | Preset::ExposureJump => (
                World::Room,
                paths::room_orbit(
                    frames,
                    (ROOM_ORBIT_FRAMES as f64 / speed).round().max(1.0) as usize,
                    seed,
                ),
            ),
            Preset::TexturelessCorridor => (
                World::Corridor,
                paths::straight(Vector3::new(0.0, 0.0, 0.0), frames, 0.1 * speed),
            ),
        };
        let poses: Vec<Se3> = poses.into_iter().take(frames).collect();
        let scene = match world {
            World::City => scene::city(seed, &block),
            World::Room => scene::room(seed),
            World::Corridor => scene::corridor(seed),
        };
        let mut rng = rng::SplitMix64::new(seed ^ 0xE4F0);
        let phase = rng.range(0.0, std::f64::consts::TAU);
        let effects = (0..frames)
            .map(|i| {
                // Slow auto-exposure breathing of +-4 %.
                let mut gain = 1.0 + 0.04 * ((i as f64) * 0.07 + phase).sin();
                if spec.preset == Preset::ExposureJump && i >= frames / 2 {
                    gain *= 1.6;
                }
                let (blur_samples, shutter) = if spec.preset == Preset::FastMotion {
                    (5, 0.6)
                } else {
                    (1, 0.5)
                };
                Effects {
                    gain: gain as f32,
                    vignetting: spec.vignetting,
                    noise_sigma: spec.noise_sigma,
                    blur_samples,
                    shutter,
                }
            })
            .collect();
        let period = spec.preset.frame_period_ns();
        let loops = match world {
            World::City => LoopCriteria {
                radius_m: 6.0,
                max_angle_rad: 30f64.to_radians(),
                min_gap_frames: 50,
            },
            World::Room | World::Corridor => LoopCriteria {
                radius_m: 0.6,
                max_angle_rad: 30f64.to_radians(),
                min_gap_frames: 60,
            },
        };
        Ok(Self {
            spec: spec.clone(),
            camera,
            scene,
            poses,
            effects,
            timestamps_ns: (0..frames as i64).map(|i| i * period).collect(),
            loops,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The textures of this sequence (deterministic from the seed).
    pub fn textures(&self) -> TextureSet {
        TextureSet::new(self.spec.seed, self.spec.texture_size)
    }

    /// A renderer for this sequence's camera.
    pub fn renderer<'a>(&self, textures: &'a TextureSet) -> Renderer<'a> {
        Renderer::new(self.camera, textures)
    }

    /// Renders frame `i` (clamped to the last frame).
    pub fn render_frame(&self, renderer: &mut Renderer<'_>, i: usize) -> GrayImage {
        let i = i.min(self.len().saturating_sub(1));
        let previous = i.checked_sub(1).map(|p| &self.poses[p]);
        let noise_seed = rng::hash3(self.spec.seed, i as u64, 0x4015E);
        renderer.render(
            &self.scene,
            &self.poses[i],
            previous,
            &self.effects[i],
            noise_seed,
        )
    }

    /// Ground truth `world_from_cam` with timestamps (relative to the first frame).
    pub fn ground_truth(&self) -> Trajectory {
        Trajectory::from_se3(
            self.poses
                .iter()
                .enumerate()
                .map(|(i, p)| (i as u64, Some(self.timestamps_ns[i]), *p)),
        )
    }

    /// Loop ground truth: `(query, reference)` frame pairs whose camera centres are within the
    /// radius, whose optical axes differ by less than the angle, and which are at least the gap
    /// apart.
    pub fn loop_pairs(&self) -> Vec<(usize, usize)> {
        let c = &self.loops;
        let cos_max = c.max_angle_rad.cos();
        let mut out = Vec::new();
        for (q, pq) in self.poses.iter().enumerate() {
            let zq = pq.transform_vector(&Vector3::z());
            let Some(last_ref) = q.checked_sub(c.min_gap_frames) else {
                continue;
            };
            for (r, pr) in self.poses.iter().enumerate().take(last_ref + 1) {
                let zr = pr.transform_vector(&Vector3::z());
                if (pq.translation - pr.translation).norm() <= c.radius_m && zq.dot(&zr) >= cos_max
                {
                    out.push((q, r));
                }
            }
        }
        out
    }
}

/// Which layouts to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layouts {
    /// KITTI odometry: `image_0/`, `calib.txt`, `times.txt`, `poses.txt` at the output root.
    pub kitti: bool,
    /// EuRoC MAV: `mav0/cam0/{data.csv,data/,sensor.yaml}`, `mav0/state_groundtruth_estimate0/data.csv`.
    pub euroc: bool,
}

impl Default for Layouts {
    fn default() -> Self {
        Self {
            kitti: true,
            euroc: true,
        }
    }
}

/// What [`write_sequence`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct Written {
    /// The output folder.
    pub dir: PathBuf,
    /// Frames written.
    pub frames: usize,
    /// Loop ground-truth pairs.
    pub loop_pairs: usize,
    /// Total bytes of PNG images (one layout).
    pub image_bytes: u64,
}

/// PNG compression of written frames (zlib's default level: about a fifth smaller than `Fast`).
const PNG_COMPRESSION: image::codecs::png::CompressionType =
    image::codecs::png::CompressionType::Default;

fn png_bytes(img: &GrayImage, path: &Path) -> Result<Vec<u8>> {
    use image::ImageEncoder as _;
    let mut buf = Vec::new();
    let encoder = image::codecs::png::PngEncoder::new_with_quality(
        &mut buf,
        PNG_COMPRESSION,
        image::codecs::png::FilterType::Adaptive,
    );
    encoder
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::L8,
        )
        .map_err(|e| DataError::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok(buf)
}

/// Renders every frame and writes the sequence into `dir` (KITTI layout at the root, EuRoC under
/// `mav0/`), with `loops.txt` (`query_idx ref_idx`, 0-based) and `synth.txt` (the spec).
/// `progress` is called after each frame with `(done, total)`.
///
/// # Errors
/// I/O errors naming the file.
pub fn write_sequence(
    seq: &Sequence,
    dir: &Path,
    layouts: Layouts,
    mut progress: impl FnMut(usize, usize),
) -> Result<Written> {
    let textures = seq.textures();
    let mut renderer = seq.renderer(&textures);
    let cam = seq.camera;
    let kitti_img = dir.join("image_0");
    let euroc_cam = dir.join("mav0/cam0");
    let euroc_img = euroc_cam.join("data");
    for d in [
        layouts.kitti.then_some(&kitti_img),
        layouts.euroc.then_some(&euroc_img),
    ]
    .into_iter()
    .flatten()
    {
        std::fs::create_dir_all(d).map_err(|e| DataError::io(d, e))?;
    }
    let mut image_bytes = 0u64;
    let mut csv = String::from("#timestamp [ns],filename\n");
    for i in 0..seq.len() {
        let img = seq.render_frame(&mut renderer, i);
        let name = format!("{:06}.png", i);
        let bytes = png_bytes(&img, &kitti_img.join(&name))?;
        image_bytes += bytes.len() as u64;
        if layouts.kitti {
            write_atomic(&kitti_img.join(&name), &bytes)?;
        }
        if layouts.euroc {
            let ts = START_NS + seq.timestamps_ns[i];
            let _ = writeln!(csv, "{ts},{ts}.png");
            write_atomic(&euroc_img.join(format!("{ts}.png")), &bytes)?;
        }
        progress(i + 1, seq.len());
    }
    let gt = seq.ground_truth();
    if layouts.kitti {
        let p = format!(
            "{:e} 0 {:e} 0 0 {:e} {:e} 0 0 0 1 0",
            cam.fx, cam.cx, cam.fy, cam.cy
        );
        let calib: String = (0..4).map(|k| format!("P{k}: {p}\n")).collect();
        write_atomic(&dir.join("calib.txt"), calib.as_bytes())?;
        let times: String = seq
            .timestamps_ns
            .iter()
            .map(|t| format!("{:.6e}\n", *t as f64 * 1e-9))
            .collect();
        write_atomic(&dir.join("times.txt"), times.as_bytes())?;
        crate::write_trajectory(&dir.join("poses.txt"), &gt, TrajectoryFormat::Kitti)?;
    }
    if layouts.euroc {
        write_atomic(&euroc_cam.join("data.csv"), csv.as_bytes())?;
        let yaml = format!(
            "%YAML:1.0\n# dkslam synthetic camera ({} seed {})\nsensor_type: camera\ncomment: dkslam synth\n\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n\nrate_hz: {}\nresolution: [{}, {}]\ncamera_model: pinhole\nintrinsics: [{}, {}, {}, {}] #fu, fv, cu, cv\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n",
            seq.spec.preset,
            seq.spec.seed,
            1e9 / seq.spec.preset.frame_period_ns() as f64,
            cam.width,
            cam.height,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy
        );
        write_atomic(&euroc_cam.join("sensor.yaml"), yaml.as_bytes())?;
        let mut body = String::from("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n");
        for (i, p) in seq.poses.iter().enumerate() {
            let q = p.rotation;
            let t = p.translation;
            let _ = writeln!(
                body,
                "{},{},{},{},{},{},{},{},0,0,0,0,0,0,0,0,0",
                START_NS + seq.timestamps_ns[i],
                t.x,
                t.y,
                t.z,
                q.w,
                q.i,
                q.j,
                q.k
            );
        }
        write_atomic(
            &dir.join("mav0/state_groundtruth_estimate0/data.csv"),
            body.as_bytes(),
        )?;
    }
    let pairs = seq.loop_pairs();
    let loops: String = pairs.iter().map(|(q, r)| format!("{q} {r}\n")).collect();
    write_atomic(&dir.join("loops.txt"), loops.as_bytes())?;
    let s = &seq.spec;
    let meta = format!(
        "# dkslam synthetic sequence (regenerate with: cargo xtask synth --preset {} --seed {} --size {}x{} --frames {} --speed {} --texture-size {} --noise {})\ngenerator_version = {SYNTH_VERSION}\npreset = \"{}\"\nseed = {}\nspeed = {}\nwidth = {}\nheight = {}\nfocal_px = {}\nframes = {}\ntexture_size = {}\nnoise_sigma = {}\nvignetting = {}\nloop_radius_m = {}\nloop_max_angle_deg = {}\nloop_min_gap_frames = {}\nloop_pairs = {}\n",
        s.preset, s.seed, s.width, s.height, seq.len(), s.speed, s.texture_size, s.noise_sigma, s.preset, s.seed, s.speed, s.width, s.height, cam.fx, seq.len(), s.texture_size, s.noise_sigma, s.vignetting,
        seq.loops.radius_m, seq.loops.max_angle_rad.to_degrees(), seq.loops.min_gap_frames, pairs.len()
    );
    write_atomic(&dir.join("synth.txt"), meta.as_bytes())?;
    Ok(Written {
        dir: dir.to_path_buf(),
        frames: seq.len(),
        loop_pairs: pairs.len(),
        image_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(preset: Preset) -> SequenceSpec {
        SequenceSpec {
            width: 64,
            height: 48,
            texture_size: 64,
            ..SequenceSpec::new(preset)
        }
    }

    #[test]
    fn rendering_is_deterministic_and_independent_of_thread_count() {
        let seq = Sequence::new(&SequenceSpec {
            frames: Some(4),
            ..small(Preset::CityLoop)
        })
        .unwrap();
        let textures = seq.textures();
        let mut r = seq.renderer(&textures);
        let a = seq.render_frame(&mut r, 3);
        let b = seq.render_frame(&mut r, 3);
        assert_eq!(a, b);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let c = one.install(|| {
            let t = seq.textures();
            let mut r = seq.renderer(&t);
            seq.render_frame(&mut r, 3)
        });
        assert_eq!(
            a, c,
            "1 thread and the default pool must give the same bytes"
        );
        let other = Sequence::new(&SequenceSpec {
            frames: Some(4),
            seed: 2,
            ..small(Preset::CityLoop)
        })
        .unwrap();
        let t2 = other.textures();
        let mut r2 = other.renderer(&t2);
        assert_ne!(
            a,
            other.render_frame(&mut r2, 3),
            "another seed gives another sequence"
        );
    }

    #[test]
    fn presets_parse_and_bad_specs_are_refused() {
        for p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
        }
        let e = "city".parse::<Preset>().unwrap_err();
        assert!(e.to_string().contains("city-loop"), "{e}");
        assert!(Sequence::new(&SequenceSpec {
            speed: 0.0,
            ..small(Preset::CityLoop)
        })
        .is_err());
        assert!(Sequence::new(&SequenceSpec {
            frames: Some(0),
            ..small(Preset::CityLoop)
        })
        .is_err());
        assert!(Sequence::new(&SequenceSpec {
            width: 4,
            ..small(Preset::CityLoop)
        })
        .is_err());
    }

    #[test]
    fn hard_cases_have_their_defining_property() {
        // Pure rotation: one camera centre, changing orientation.
        let s = Sequence::new(&small(Preset::PureRotation)).unwrap();
        assert!(s.poses.iter().all(|p| p.translation.norm() < 1e-12));
        assert!(s.poses.iter().any(|p| p.angle() > 0.2));
        // Static: every pose equal.
        let s = Sequence::new(&small(Preset::Static)).unwrap();
        assert!(s.poses.windows(2).all(|w| w[0] == w[1]));
        // Exposure jump: the gain rises by 60 % at the middle.
        let s = Sequence::new(&small(Preset::ExposureJump)).unwrap();
        let m = s.len() / 2;
        assert!(s.effects[m].gain / s.effects[m - 1].gain > 1.5);
        // Fast motion: 3 m per frame with motion blur.
        let s = Sequence::new(&small(Preset::FastMotion)).unwrap();
        let step = (s.poses[1].translation - s.poses[0].translation).norm();
        assert!((step - 3.0).abs() < 0.2, "{step}");
        assert!(s.effects[1].blur_samples > 1);
        // Room orbit returns to its start.
        let s = Sequence::new(&small(Preset::RoomOrbit)).unwrap();
        let first = s.poses[0].translation;
        let last = s.poses[s.len() - 1].translation;
        assert!((first - last).norm() < 0.1, "{}", (first - last).norm());
        assert!(!s.loop_pairs().is_empty());
    }

    #[test]
    fn exposure_jump_brightens_the_image() {
        let s = Sequence::new(&small(Preset::ExposureJump)).unwrap();
        let t = s.textures();
        let mut r = s.renderer(&t);
        let m = s.len() / 2;
        let mean = |img: &GrayImage| {
            img.as_raw().iter().map(|&v| v as f64).sum::<f64>() / img.as_raw().len() as f64
        };
        let before = mean(&s.render_frame(&mut r, m - 1));
        let after = mean(&s.render_frame(&mut r, m));
        assert!(after > 1.3 * before, "{before} -> {after}");
    }
}
