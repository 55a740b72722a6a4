//! Python bindings of dkslam: the native module `dkslam._dkslam` of the `dkslam` wheel
//! (`cargo xtask wheel`). The Python package around it (`python/dkslam/`) turns numpy arrays
//! into the plain values this module takes (image bytes with their size, lists of floats) and
//! its results back into arrays; users import `dkslam`, not this module.
//!
//! Built with PyO3 against the stable ABI (abi3, CPython 3.9 and later), so one wheel serves
//! every interpreter. Every call that runs the SLAM releases the GIL. Rust errors become
//! Python exceptions with the same message: `ValueError` for bad input (a configuration field,
//! an image size, a calibration file), `OSError` for files that cannot be read or written, and
//! `RuntimeError` for the rest.
//!
//! Depends on `dkslam` (the SLAM), `dkslam-data` (dataset readers, calibration, trajectories,
//! metrics) and `dkslam-geom` in the workspace; externally on `pyo3` and `serde_json` (a
//! configuration given as a Python dict arrives as JSON).

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use dkslam::{
    AsyncSlam, FrameOutcome, GrayImage, Observer, PinholeCamera, Se3, Slam, SlamConfig, SlamError,
    TrackingState,
};
use dkslam_data::metrics::{self, Association, Delta, ErrorStats};
use dkslam_data::{Dataset, Trajectory, TrajectoryFormat};
use dkslam_geom::AlignmentKind;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

fn slam_err(e: SlamError) -> PyErr {
    let msg = e.to_string();
    match e {
        SlamError::Config(_) | SlamError::ImageSize { .. } | SlamError::Timestamp { .. } => {
            PyValueError::new_err(msg)
        }
        SlamError::Map(dkslam_map::MapError::Io(_)) => PyOSError::new_err(msg),
        SlamError::Map(dkslam_map::MapError::Format(_)) => PyValueError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

fn data_err(e: dkslam_data::DataError) -> PyErr {
    let msg = e.to_string();
    match e {
        dkslam_data::DataError::Missing { .. } => PyFileNotFoundError::new_err(msg),
        dkslam_data::DataError::Io(_) | dkslam_data::DataError::Read { .. } => {
            PyOSError::new_err(msg)
        }
        _ => PyValueError::new_err(msg),
    }
}

/// A pinhole camera (`dkslam.Camera`): intrinsics in pixels, the image size, and the
/// radial-tangential distortion `k1, k2, p1, p2, k3` (all zero for none).
#[pyclass(module = "dkslam._dkslam", name = "Camera", frozen)]
#[derive(Clone, Debug)]
struct PyCamera {
    camera: PinholeCamera,
}

#[pymethods]
impl PyCamera {
    #[new]
    #[pyo3(signature = (fx, fy, cx, cy, width, height, distortion = None))]
    fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
        distortion: Option<[f64; 5]>,
    ) -> PyResult<Self> {
        let d = match distortion {
            None => dkslam_geom::Distortion::None,
            Some([k1, k2, p1, p2, k3]) => dkslam_geom::Distortion::RadTan { k1, k2, p1, p2, k3 },
        };
        let camera = PinholeCamera::new(fx, fy, cx, cy, width, height, d)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Self { camera })
    }

    /// The `P0:` row of a KITTI odometry `calib.txt`, with the image size.
    #[staticmethod]
    fn from_kitti(path: PathBuf, width: u32, height: u32) -> PyResult<Self> {
        let camera =
            dkslam_data::calib::read_kitti_calib(&path, width, height).map_err(data_err)?;
        Ok(Self { camera })
    }

    /// A EuRoC MAV `cam0/sensor.yaml`.
    #[staticmethod]
    fn from_euroc(path: PathBuf) -> PyResult<Self> {
        let info = dkslam_data::calib::read_euroc_sensor_yaml(&path).map_err(data_err)?;
        Ok(Self {
            camera: info.camera,
        })
    }

    /// The camera of an ORB-SLAM3 settings file (PinHole only).
    #[staticmethod]
    fn from_orbslam3(path: PathBuf) -> PyResult<Self> {
        let camera = dkslam_data::calib::read_orbslam3_settings(&path).map_err(data_err)?;
        Ok(Self { camera })
    }

    #[getter]
    fn fx(&self) -> f64 {
        self.camera.fx
    }
    #[getter]
    fn fy(&self) -> f64 {
        self.camera.fy
    }
    #[getter]
    fn cx(&self) -> f64 {
        self.camera.cx
    }
    #[getter]
    fn cy(&self) -> f64 {
        self.camera.cy
    }
    #[getter]
    fn width(&self) -> u32 {
        self.camera.width
    }
    #[getter]
    fn height(&self) -> u32 {
        self.camera.height
    }
    /// `(k1, k2, p1, p2, k3)`, or `None` without distortion.
    #[getter]
    fn distortion(&self) -> Option<(f64, f64, f64, f64, f64)> {
        match self.camera.distortion {
            dkslam_geom::Distortion::None => None,
            dkslam_geom::Distortion::RadTan { k1, k2, p1, p2, k3 } => Some((k1, k2, p1, p2, k3)),
        }
    }

    fn __repr__(&self) -> String {
        let c = &self.camera;
        format!(
            "Camera(fx={}, fy={}, cx={}, cy={}, width={}, height={}, distortion={:?})",
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.width,
            c.height,
            self.distortion()
        )
    }
}

/// A configuration from `None` (the defaults), a TOML file path, or JSON text (a Python dict,
/// serialised by the package).
#[pyfunction]
#[pyo3(signature = (path = None, json = None))]
fn _config_toml(path: Option<PathBuf>, json: Option<&str>) -> PyResult<String> {
    Ok(config(path, json)?.to_toml())
}

fn config(path: Option<PathBuf>, json: Option<&str>) -> PyResult<SlamConfig> {
    match (path, json) {
        (Some(p), _) => SlamConfig::from_file(&p).map_err(slam_err),
        (None, Some(j)) => {
            let c: SlamConfig = serde_json::from_str(j)
                .map_err(|e| PyValueError::new_err(format!("configuration: {e}")))?;
            c.validate().map_err(slam_err)?;
            Ok(c)
        }
        (None, None) => Ok(SlamConfig::default()),
    }
}

/// The 16 numbers of a pose as a row-major 4x4 matrix.
fn matrix(p: &Se3) -> Vec<f64> {
    let m = p.to_matrix();
    (0..4)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .map(|(r, c)| m[(r, c)])
        .collect()
}

/// The state's kind and, when not tracked, why.
fn state_parts(state: &TrackingState) -> (&'static str, Option<String>) {
    match state {
        TrackingState::NotInitialised(why) => ("not_initialised", Some(format!("{why:?}"))),
        TrackingState::Initialised => ("initialised", None),
        TrackingState::Ok => ("ok", None),
        TrackingState::Lost(why) => ("lost", Some(format!("{why:?}"))),
    }
}

/// Keeps each frame's keypoints (level-0 pixels) for its report, by frame index.
#[derive(Debug, Default)]
struct KeypointTap {
    frames: Arc<Mutex<std::collections::BTreeMap<usize, Vec<f32>>>>,
}

impl Observer for KeypointTap {
    fn frame_input(
        &mut self,
        index: usize,
        _timestamp_ns: i64,
        _image: &dkslam_features::ImageF32,
        features: &dkslam_features::Features,
    ) {
        let xy: Vec<f32> = features.keypoints.iter().flat_map(|k| [k.x, k.y]).collect();
        if let Ok(mut m) = self.frames.lock() {
            m.insert(index, xy);
        }
    }
}

/// What one frame gave: the fields of `dkslam.FrameReport` before the package turns them
/// into arrays.
#[pyclass(module = "dkslam._dkslam", name = "RawReport", frozen, get_all)]
#[derive(Debug)]
struct RawReport {
    index: usize,
    timestamp_ns: i64,
    state: &'static str,
    reason: Option<String>,
    pose: Option<Vec<f64>>,
    keypoints: Py<PyBytes>,
    tracked: usize,
    keyframe: Option<u64>,
    loop_closed: bool,
    map_keyframes: usize,
    map_landmarks: usize,
    times_ms: Vec<(&'static str, f64)>,
    coarse_verdict: Option<&'static str>,
    coarse: Option<Vec<(&'static str, f64)>>,
}

fn raw_report(py: Python<'_>, o: &FrameOutcome, keypoints: Option<Vec<f32>>) -> RawReport {
    let (state, reason) = state_parts(&o.report.state);
    let kp: Vec<u8> = keypoints
        .unwrap_or_default()
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let t = &o.report.times;
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    RawReport {
        index: o.report.index,
        timestamp_ns: o.report.timestamp_ns,
        state,
        reason,
        pose: o.report.world_from_cam.as_ref().map(matrix),
        keypoints: PyBytes::new(py, &kp).unbind(),
        tracked: o.report.tracked,
        keyframe: o.report.keyframe.map(|k| k.0),
        loop_closed: o.loop_closure.is_some(),
        map_keyframes: o.map_keyframes,
        map_landmarks: o.map_landmarks,
        times_ms: vec![
            ("extract", ms(t.extract)),
            ("init", ms(t.init)),
            ("coarse", ms(t.coarse)),
            ("fine", ms(t.fine)),
            ("local_map", ms(t.local_map)),
            ("keyframe", ms(t.keyframe)),
            ("loop", ms(o.loop_time)),
            ("handover", ms(t.handover)),
            ("total", ms(o.latency)),
        ],
        coarse_verdict: o.report.coarse.as_ref().map(|c| c.verdict.name()),
        coarse: o.report.coarse.as_ref().map(coarse_fields),
    }
}

/// The coarse stage's record of a frame, as numbers (`coarse.csv`'s columns; errors against
/// the final pose only on tracked frames).
fn coarse_fields(c: &dkslam::CoarseReport) -> Vec<(&'static str, f64)> {
    let mut v = vec![
        ("points", c.points as f64),
        ("patches", c.patches as f64),
        ("iterations", c.iterations as f64),
        ("cost_before", f64::from(c.cost_before)),
        ("cost_after", f64::from(c.cost_after)),
        ("gain", f64::from(c.gain)),
        ("bias", f64::from(c.bias)),
        ("from_prediction_rot_deg", c.from_prediction.rotation_deg),
        ("from_prediction_trans", c.from_prediction.translation),
    ];
    let mut diff = |name_rot, name_trans, d: &Option<dkslam::PoseDifference>| {
        if let Some(d) = d {
            v.push((name_rot, d.rotation_deg));
            v.push((name_trans, d.translation));
        }
    };
    diff("error_rot_deg", "error_trans", &c.error);
    diff(
        "prediction_error_rot_deg",
        "prediction_error_trans",
        &c.prediction_error,
    );
    diff("motion_rot_deg", "motion_trans", &c.motion);
    v
}

fn gray(data: &[u8], width: u32, height: u32) -> PyResult<GrayImage> {
    if data.len() != width as usize * height as usize {
        return Err(PyValueError::new_err(format!(
            "image: {} bytes for {width}x{height}",
            data.len()
        )));
    }
    GrayImage::from_raw(width, height, data.to_vec())
        .ok_or_else(|| PyValueError::new_err("image: bad size"))
}

/// Poses as `(timestamps_ns, row-major 4x4 matrices)` of the frames that have one.
type PoseLists = (Vec<i64>, Vec<Vec<f64>>);

fn pose_lists(trajectory: &[(i64, Option<Se3>)]) -> PoseLists {
    trajectory
        .iter()
        .filter_map(|(t, p)| p.as_ref().map(|p| (*t, matrix(p))))
        .unzip()
}

fn format_of(name: &str) -> PyResult<TrajectoryFormat> {
    match name {
        "tum" => Ok(TrajectoryFormat::Tum),
        "kitti" => Ok(TrajectoryFormat::Kitti),
        other => Err(PyValueError::new_err(format!(
            "format: {other:?} (expected \"tum\" or \"kitti\")"
        ))),
    }
}

/// Writes the posed frames of `trajectory` as `dkslam run` does: TUM (timestamps) or KITTI
/// (12 numbers and the frame's index in the run).
fn save_poses(
    trajectory: Vec<(i64, Option<Se3>)>,
    path: &std::path::Path,
    format: TrajectoryFormat,
) -> PyResult<()> {
    let indexed: Vec<(u64, Option<i64>, Se3)> = trajectory
        .into_iter()
        .enumerate()
        .filter_map(|(i, (t, p))| Some((i as u64, Some(t), p?)))
        .collect();
    let mut traj = Trajectory::from_se3(indexed);
    traj.explicit_frames = true;
    dkslam_data::write_trajectory(path, &traj, format).map_err(data_err)
}

/// The synchronous SLAM (`dkslam.Slam`).
#[pyclass(module = "dkslam._dkslam", name = "NativeSlam")]
struct PySlam {
    slam: Mutex<Slam>,
    keypoints: Arc<Mutex<std::collections::BTreeMap<usize, Vec<f32>>>>,
}

impl PySlam {
    fn wrap(mut slam: Slam) -> Self {
        let tap = KeypointTap::default();
        let keypoints = tap.frames.clone();
        slam.add_observer(Box::new(tap));
        Self {
            slam: Mutex::new(slam),
            keypoints,
        }
    }

    fn with<R>(&self, f: impl FnOnce(&mut Slam) -> PyResult<R>) -> PyResult<R> {
        let mut s = self
            .slam
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the SLAM failed in an earlier call"))?;
        f(&mut s)
    }

    fn take_keypoints(&self, index: usize) -> Option<Vec<f32>> {
        self.keypoints.lock().ok().and_then(|mut m| {
            let kp = m.remove(&index);
            // Frames whose report was never asked for (none in sync mode) are dropped.
            m.retain(|&i, _| i > index);
            kp
        })
    }
}

#[pymethods]
impl PySlam {
    #[new]
    #[pyo3(signature = (camera, config_path = None, config_json = None))]
    fn new(
        camera: &PyCamera,
        config_path: Option<PathBuf>,
        config_json: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = config(config_path, config_json)?;
        let slam = Slam::new(cfg, camera.camera).map_err(slam_err)?;
        Ok(Self::wrap(slam))
    }

    /// Opens a saved map to go on mapping in it.
    #[staticmethod]
    #[pyo3(signature = (path, config_path = None, config_json = None))]
    fn load_map(
        py: Python<'_>,
        path: PathBuf,
        config_path: Option<PathBuf>,
        config_json: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = config(config_path, config_json)?;
        let slam = py.detach(|| Slam::load_map(&path, cfg)).map_err(slam_err)?;
        Ok(Self::wrap(slam))
    }

    /// Localisation only in a saved map.
    #[staticmethod]
    #[pyo3(signature = (path, camera, config_path = None, config_json = None))]
    fn localize_in(
        py: Python<'_>,
        path: PathBuf,
        camera: &PyCamera,
        config_path: Option<PathBuf>,
        config_json: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = config(config_path, config_json)?;
        let cam = camera.camera;
        let slam = py
            .detach(|| Slam::localize_in(cfg, cam, &path))
            .map_err(slam_err)?;
        Ok(Self::wrap(slam))
    }

    /// Tracks one 8-bit grayscale image (`width * height` bytes, row-major).
    fn process(
        &self,
        py: Python<'_>,
        data: &[u8],
        width: u32,
        height: u32,
        timestamp_ns: i64,
    ) -> PyResult<RawReport> {
        let image = gray(data, width, height)?;
        let outcome = self.with(|s| {
            py.detach(|| s.process(&image, timestamp_ns))
                .map_err(slam_err)
        })?;
        let kp = self.take_keypoints(outcome.report.index);
        Ok(raw_report(py, &outcome, kp))
    }

    /// The current map's trajectory, corrected by every later BA and loop closure.
    fn trajectory(&self) -> PyResult<PoseLists> {
        self.with(|s| Ok(pose_lists(&s.trajectory())))
    }

    fn keyframe_trajectory(&self) -> PyResult<PoseLists> {
        self.with(|s| {
            Ok(s.keyframe_trajectory()
                .iter()
                .map(|(t, p)| (*t, matrix(p)))
                .unzip())
        })
    }

    fn save_trajectory(&self, py: Python<'_>, path: PathBuf, format: &str) -> PyResult<()> {
        let format = format_of(format)?;
        self.with(|s| {
            let traj = s.trajectory();
            py.detach(move || save_poses(traj, &path, format))
        })
    }

    fn save_map(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        self.with(|s| {
            py.detach(move || {
                let s: &Slam = s;
                s.save_map(&path)
            })
            .map_err(slam_err)
        })
    }

    #[getter]
    fn frames(&self) -> PyResult<usize> {
        self.with(|s| Ok(s.frames()))
    }

    #[getter]
    fn extractor(&self) -> PyResult<String> {
        self.with(|s| Ok(s.extractor_name()))
    }

    #[getter]
    fn camera(&self) -> PyResult<PyCamera> {
        self.with(|s| {
            Ok(PyCamera {
                camera: *s.camera(),
            })
        })
    }

    /// `(keyframes, landmarks, loops closed, maps given up)`.
    fn map_counts(&self) -> PyResult<(usize, usize, usize, usize)> {
        self.with(|s| {
            Ok((
                s.map().num_keyframes(),
                s.map().num_landmarks(),
                s.loops().len(),
                s.archived_maps().len(),
            ))
        })
    }
}

/// The async SLAM (`dkslam.AsyncSlam`): extraction, tracking and global BA on their own
/// threads.
#[pyclass(module = "dkslam._dkslam", name = "NativeAsyncSlam")]
struct PyAsyncSlam {
    inner: Mutex<Option<AsyncSlam>>,
    keypoints: Arc<Mutex<std::collections::BTreeMap<usize, Vec<f32>>>>,
}

impl PyAsyncSlam {
    fn with<R>(&self, f: impl FnOnce(&mut AsyncSlam) -> PyResult<R>) -> PyResult<R> {
        let mut g = self
            .inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the SLAM failed in an earlier call"))?;
        match g.as_mut() {
            Some(a) => f(a),
            None => Err(PyRuntimeError::new_err("finish() was called already")),
        }
    }

    fn report(&self, py: Python<'_>, o: &FrameOutcome) -> RawReport {
        let kp = self
            .keypoints
            .lock()
            .ok()
            .and_then(|mut m| m.remove(&o.report.index));
        raw_report(py, o, kp)
    }
}

#[pymethods]
impl PyAsyncSlam {
    #[new]
    #[pyo3(signature = (camera, config_path = None, config_json = None))]
    fn new(
        camera: &PyCamera,
        config_path: Option<PathBuf>,
        config_json: Option<&str>,
    ) -> PyResult<Self> {
        let cfg = config(config_path, config_json)?;
        let mut slam = Slam::new(cfg, camera.camera).map_err(slam_err)?;
        let tap = KeypointTap::default();
        let keypoints = tap.frames.clone();
        slam.add_observer(Box::new(tap));
        let inner = AsyncSlam::from_slam(slam).map_err(slam_err)?;
        Ok(Self {
            inner: Mutex::new(Some(inner)),
            keypoints,
        })
    }

    /// Hands an image over; blocks while the input queue is full.
    fn submit(
        &self,
        py: Python<'_>,
        data: &[u8],
        width: u32,
        height: u32,
        timestamp_ns: i64,
    ) -> PyResult<()> {
        let image = gray(data, width, height)?;
        self.with(|a| {
            py.detach(|| a.submit(image, timestamp_ns))
                .map_err(slam_err)
        })
    }

    /// The next report, waiting for it; `None` when none is pending.
    fn recv(&self, py: Python<'_>) -> PyResult<Option<RawReport>> {
        let next = self.with(|a| Ok(py.detach(|| a.recv())))?;
        match next {
            None => Ok(None),
            Some(Ok(o)) => Ok(Some(self.report(py, &o))),
            Some(Err(e)) => Err(slam_err(e)),
        }
    }

    /// A report if one is ready, without waiting.
    fn try_recv(&self, py: Python<'_>) -> PyResult<Option<RawReport>> {
        let next = self.with(|a| Ok(a.try_recv()))?;
        match next {
            None => Ok(None),
            Some(Ok(o)) => Ok(Some(self.report(py, &o))),
            Some(Err(e)) => Err(slam_err(e)),
        }
    }

    #[getter]
    fn pending(&self) -> PyResult<usize> {
        self.with(|a| Ok(a.pending()))
    }

    /// Waits for every frame, stops the threads, and returns the synchronous SLAM (its map
    /// and trajectory) with the reports not received yet.
    fn finish(&self, py: Python<'_>) -> PyResult<(PySlam, Vec<RawReport>)> {
        let a = self
            .inner
            .lock()
            .map_err(|_| PyRuntimeError::new_err("the SLAM failed in an earlier call"))?
            .take()
            .ok_or_else(|| PyRuntimeError::new_err("finish() was called already"))?;
        let (slam, rest) = py.detach(|| a.finish()).map_err(slam_err)?;
        let reports = rest.iter().map(|o| self.report(py, o)).collect();
        Ok((
            PySlam {
                slam: Mutex::new(slam),
                keypoints: self.keypoints.clone(),
            },
            reports,
        ))
    }
}

/// Where a dataset's images come from.
enum Source {
    Disk(Box<dyn Dataset + Send + Sync>),
    Synthetic {
        seq: Box<dkslam_data::synth::Sequence>,
        textures: Box<dkslam_data::synth::TextureSet>,
    },
}

/// A dataset on disk (`dkslam.datasets.kitti/euroc/tum`) or a rendered synthetic sequence
/// (`dkslam.datasets.synthetic`).
#[pyclass(module = "dkslam._dkslam", name = "NativeDataset")]
struct PyDataset {
    source: Source,
}

impl std::fmt::Debug for PyDataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PyDataset")
            .field("name", &self.name())
            .finish()
    }
}

#[pymethods]
impl PyDataset {
    #[new]
    #[pyo3(signature = (kind, path, camera = None))]
    fn new(kind: &str, path: PathBuf, camera: Option<&PyCamera>) -> PyResult<Self> {
        let dataset: Box<dyn Dataset + Send + Sync> = match kind {
            "kitti" => Box::new(dkslam_data::KittiOdometry::open(&path).map_err(data_err)?),
            "euroc" => Box::new(dkslam_data::EurocMav::open(&path).map_err(data_err)?),
            "tum" => Box::new(
                dkslam_data::TumRgbd::open(&path, camera.map(|c| c.camera)).map_err(data_err)?,
            ),
            other => {
                return Err(PyValueError::new_err(format!(
                    "dataset kind {other:?} (expected kitti, euroc or tum)"
                )))
            }
        };
        Ok(Self {
            source: Source::Disk(dataset),
        })
    }

    /// A synthetic sequence of `dkslam-data`'s renderer, as `dkslam run --synthetic` renders
    /// it (the room orbit goes round twice unless `frames` is given).
    #[staticmethod]
    #[pyo3(signature = (preset, frames = None, width = 640, height = 480, seed = 1, speed = 1.0))]
    fn synthetic(
        preset: &str,
        frames: Option<usize>,
        width: u32,
        height: u32,
        seed: u64,
        speed: f64,
    ) -> PyResult<Self> {
        use dkslam_data::synth::{Preset, Sequence, SequenceSpec};
        let p: Preset = preset
            .parse()
            .map_err(|e| PyValueError::new_err(format!("preset: {e}")))?;
        let mut spec = SequenceSpec::new(p);
        (spec.width, spec.height, spec.seed, spec.speed) = (width, height, seed, speed);
        spec.frames = frames;
        if p == Preset::RoomOrbit && frames.is_none() {
            spec.frames = Some((2.0 * p.default_frames() as f64 / speed).round() as usize);
        }
        let seq = Sequence::new(&spec).map_err(data_err)?;
        let textures = seq.textures();
        Ok(Self {
            source: Source::Synthetic {
                seq: Box::new(seq),
                textures: Box::new(textures),
            },
        })
    }

    fn __len__(&self) -> usize {
        match &self.source {
            Source::Disk(d) => d.len(),
            Source::Synthetic { seq, .. } => seq.len(),
        }
    }

    #[getter]
    fn name(&self) -> String {
        match &self.source {
            Source::Disk(d) => d.name().to_string(),
            Source::Synthetic { seq, .. } => format!("synthetic/{}", seq.spec.preset.name()),
        }
    }

    #[getter]
    fn camera(&self) -> PyCamera {
        let camera = match &self.source {
            Source::Disk(d) => *d.camera(),
            Source::Synthetic { seq, .. } => seq.camera,
        };
        PyCamera { camera }
    }

    /// Frame `i` as `(bytes, width, height, timestamp_ns)`.
    fn frame(&self, py: Python<'_>, i: usize) -> PyResult<(Py<PyBytes>, u32, u32, i64)> {
        let n = self.__len__();
        if i >= n {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "frame {i} of {n} frames"
            )));
        }
        let (img, t) = match &self.source {
            Source::Disk(d) => {
                let f = d
                    .frame(i)
                    .ok_or_else(|| pyo3::exceptions::PyIndexError::new_err("no frame"))?;
                (
                    py.detach(|| f.load_gray()).map_err(data_err)?,
                    f.timestamp_ns,
                )
            }
            Source::Synthetic { seq, textures } => {
                let (seq, textures) = (&**seq, &**textures);
                let img = py.detach(|| {
                    let mut r = seq.renderer(textures);
                    seq.render_frame(&mut r, i)
                });
                (img, seq.timestamps_ns[i])
            }
        };
        let (w, h) = img.dimensions();
        Ok((PyBytes::new(py, img.as_raw()).unbind(), w, h, t))
    }

    /// The ground truth as pose lists, or `None`.
    fn ground_truth(&self) -> Option<PoseLists> {
        let owned;
        let gt = match &self.source {
            Source::Disk(d) => d.ground_truth()?,
            Source::Synthetic { seq, .. } => {
                owned = seq.ground_truth();
                &owned
            }
        };
        let t: Vec<i64> = gt
            .poses
            .iter()
            .map(|p| p.timestamp_ns.unwrap_or(p.frame as i64))
            .collect();
        let m = gt.poses.iter().map(|p| matrix(&p.se3())).collect();
        Some((t, m))
    }
}

fn trajectory_from(
    source: &Bound<'_, PyAny>,
    what: &str,
) -> PyResult<(Trajectory, bool /* from a KITTI file */)> {
    if let Ok(path) = source.extract::<PathBuf>() {
        let format = dkslam_data::detect_format(&path).map_err(data_err)?;
        let t = dkslam_data::read_trajectory(&path, format).map_err(data_err)?;
        let by_frame = format == TrajectoryFormat::Kitti && !t.has_timestamps();
        return Ok((t, by_frame));
    }
    let (times, poses): (Vec<i64>, Vec<Vec<f64>>) = source.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "{what}: expected a trajectory file path or (timestamps_ns, poses)"
        ))
    })?;
    if times.len() != poses.len() {
        return Err(PyValueError::new_err(format!(
            "{what}: {} timestamps for {} poses",
            times.len(),
            poses.len()
        )));
    }
    let mut se3 = Vec::with_capacity(poses.len());
    for (i, (t, m)) in times.iter().zip(&poses).enumerate() {
        if m.len() != 16 || m.iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "{what}: pose {i} is not a finite 4x4 matrix"
            )));
        }
        let m4 = dkslam_geom::Matrix4::from_row_slice(m);
        se3.push((i as u64, Some(*t), Se3::from_matrix(&m4)));
    }
    Ok((Trajectory::from_se3(se3), false))
}

fn alignment(name: Option<&str>) -> PyResult<Option<AlignmentKind>> {
    match name {
        None | Some("none") => Ok(None),
        Some("se3") => Ok(Some(AlignmentKind::Se3)),
        Some("sim3") => Ok(Some(AlignmentKind::Sim3)),
        Some(other) => Err(PyValueError::new_err(format!(
            "align: {other:?} (expected \"sim3\", \"se3\" or None)"
        ))),
    }
}

fn stats_dict<'py>(py: Python<'py>, s: &ErrorStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("rmse", s.rmse)?;
    d.set_item("mean", s.mean)?;
    d.set_item("median", s.median)?;
    d.set_item("std", s.std)?;
    d.set_item("min", s.min)?;
    d.set_item("max", s.max)?;
    d.set_item("sse", s.sse)?;
    d.set_item("count", s.count)?;
    Ok(d)
}

fn pairs_of(
    gt: &Bound<'_, PyAny>,
    est: &Bound<'_, PyAny>,
    max_diff_s: f64,
) -> PyResult<metrics::PosePairs> {
    let (g, g_kitti) = trajectory_from(gt, "gt")?;
    let (e, e_kitti) = trajectory_from(est, "est")?;
    let how = if g_kitti && e_kitti {
        Association::Frame
    } else {
        Association::by_timestamp((max_diff_s * 1e9).round() as i64)
    };
    metrics::associate(&g, &e, how).map_err(data_err)
}

/// evo's APE on the translation part (`evo_ape`): `align` is "sim3" (monocular), "se3" or
/// None; poses are paired by timestamp within `max_diff_s` (evo's 0.01 s), or by
/// frame for two KITTI files.
#[pyfunction]
#[pyo3(signature = (gt, est, align = Some("sim3"), max_diff_s = 0.01))]
fn ate<'py>(
    py: Python<'py>,
    gt: &Bound<'py, PyAny>,
    est: &Bound<'py, PyAny>,
    align: Option<&str>,
    max_diff_s: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = alignment(align)?;
    let pairs = pairs_of(gt, est, max_diff_s)?;
    let r = py.detach(|| metrics::ate(&pairs, kind)).map_err(data_err)?;
    let d = stats_dict(py, &r.stats)?;
    d.set_item("scale", r.scale)?;
    d.set_item("errors", r.errors)?;
    Ok(d)
}

/// evo's RPE (`evo_rpe`): `delta` in frames (`delta_unit="f"`) or metres ("m"),
/// consecutive pairs or `all_pairs`; translation errors in metres, rotation in degrees.
#[pyfunction]
#[pyo3(signature = (gt, est, delta = 1.0, delta_unit = "f", align = None, all_pairs = false, max_diff_s = 0.01))]
#[allow(clippy::too_many_arguments)]
fn rpe<'py>(
    py: Python<'py>,
    gt: &Bound<'py, PyAny>,
    est: &Bound<'py, PyAny>,
    delta: f64,
    delta_unit: &str,
    align: Option<&str>,
    all_pairs: bool,
    max_diff_s: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let kind = alignment(align)?;
    let delta = match delta_unit {
        "f" if delta >= 1.0 && delta.fract() == 0.0 => Delta::Frames(delta as usize),
        "f" => {
            return Err(PyValueError::new_err(format!(
                "delta: {delta} frames (expected a whole number >= 1)"
            )))
        }
        "m" => Delta::Meters(delta),
        other => {
            return Err(PyValueError::new_err(format!(
                "delta_unit: {other:?} (expected \"f\" or \"m\")"
            )))
        }
    };
    let pairs = pairs_of(gt, est, max_diff_s)?;
    let r = py
        .detach(|| metrics::rpe(&pairs, delta, kind, all_pairs))
        .map_err(data_err)?;
    let d = PyDict::new(py);
    d.set_item("trans", stats_dict(py, &r.trans)?)?;
    d.set_item("rot_deg", stats_dict(py, &r.rot_deg)?)?;
    Ok(d)
}

/// The native module.
#[pymodule]
fn _dkslam(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyCamera>()?;
    m.add_class::<RawReport>()?;
    m.add_class::<PySlam>()?;
    m.add_class::<PyAsyncSlam>()?;
    m.add_class::<PyDataset>()?;
    m.add_function(wrap_pyfunction!(_config_toml, m)?)?;
    m.add_function(wrap_pyfunction!(ate, m)?)?;
    m.add_function(wrap_pyfunction!(rpe, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
