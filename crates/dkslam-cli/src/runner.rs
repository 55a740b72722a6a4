//! The engine of `dkslam run` (also used by `cargo xtask demo` and `cargo xtask eval kitti`):
//! reads a dataset or renders a synthetic sequence, runs [`dkslam::Slam`] frame by frame, and
//! writes the trajectories, the map, per-frame timings and a summary.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use dkslam_data::dataset::{Dataset, EurocMav, KittiOdometry, TumRgbd};
use dkslam_data::metrics::{
    associate, ate, kitti_odometry, kitti_odometry_lengths, Association, SHORT_SEGMENT_LENGTHS_M,
};
use dkslam_data::synth::{Preset, Sequence, SequenceSpec, ROOM_ORBIT_FRAMES};
use dkslam_data::trajectory::{write_trajectory, Trajectory, TrajectoryFormat};
use dkslam_geom::{AlignmentKind, PinholeCamera, Se3};
use image::GrayImage;

use dkslam::{ExtractorKind, Slam, SlamConfig};

use crate::outputs::{self, indexed_poses, to_trajectory, write_earlier_maps};

/// What `dkslam run` was asked to do: its command-line options (their help is these docs),
/// and the fields of a run started from code (`RunOptions::default()` gives the command's
/// defaults).
#[derive(Clone, Debug, clap::Args)]
pub struct RunOptions {
    /// Dataset kind and folder: `--dataset kitti PATH` (a KITTI odometry sequence folder
    /// with image_0, times.txt, calib.txt), `euroc PATH` (mav0/), `tum PATH`; without it, the
    /// synthetic sequence.
    #[arg(long, num_args = 2, value_names = ["KIND", "PATH"])]
    pub dataset: Option<Vec<String>>,
    /// The built-in synthetic sequence to render when no --dataset is given: room-orbit,
    /// city-loop, exposure-jump, fast-motion, pure-rotation, static, textureless-corridor.
    #[arg(long, default_value = "room-orbit")]
    pub synthetic: String,
    /// Speed factor of the synthetic sequence (frames scale with 1/speed).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Configuration file (`dkslam config defaults` prints every field).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Camera from an ORB-SLAM3 settings file (`Camera1.fx`, ... or `Camera.fx`, ...;
    /// PinHole only) instead of the dataset's calibration.
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// Localisation only, in a map saved by an earlier run (its map.dkmap): no new
    /// keyframes, no loop closing, poses in that map's frame ([`dkslam::Slam::localize_in`]).
    #[arg(long, value_name = "MAP")]
    pub localize_in: Option<PathBuf>,
    /// Go on mapping in a map saved by an earlier run (the first frame is relocalised in
    /// it; new keyframes and loops extend it, in its world frame; [`dkslam::Slam::load_map`]).
    #[arg(long, value_name = "MAP", conflicts_with = "localize_in")]
    pub load_map: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Process at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Start at this frame of the sequence (0-based), e.g. to go on with `--load-map`
    /// where the saved run stopped.
    #[arg(long, default_value_t = 0)]
    pub start: usize,
    /// Use the learned extractor (the bundled model unless the configuration names one).
    #[arg(long)]
    pub learned: bool,
    /// Switch loop closing off.
    #[arg(long)]
    pub no_loop: bool,
    /// Switch the photometric coarse stage on (the paper's coarse-to-fine tracking; off by
    /// default, see docs/benchmarks.md "Tracking").
    #[arg(long)]
    pub coarse: bool,
    /// Async mode ([`dkslam::AsyncSlam`]): extraction, tracking and the global BA after a loop
    /// on their own threads (the configuration's `[threading] kind = "async"` does the same;
    /// see also --local-ba-thread).
    #[arg(long = "async")]
    pub async_mode: bool,
    /// Async mode with each keyframe's local BA on a thread of its own (the configuration's
    /// `local_mapping = "local-ba-thread"`; docs/benchmarks.md, "End to end").
    #[arg(long)]
    pub local_ba_thread: bool,
    /// Async mode with each keyframe's whole local mapping (triangulation, fusion, culling,
    /// local BA) on a mapping thread while the next frames are tracked against a snapshot of
    /// the map (the configuration's `local_mapping = "mapping-thread"`; it supersedes
    /// --local-ba-thread; docs/benchmarks.md, "Mapping thread").
    #[arg(long)]
    pub mapping_thread: bool,
    /// Write a rerun recording (.rrd: camera path, keyframes, map points, image with
    /// keypoints) to this file; needs a build with `--features rerun`.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// What to do with a frame whose image cannot be used (it does not decode, is half
    /// written, or has another size): `skip` it with a warning, marked lost with its reason in
    /// timings.csv, and go on; or `stop` the run there, with exit status 1 after every output
    /// of the frames before it is written.
    #[arg(long, value_enum, default_value_t = OnBadFrame::Skip)]
    pub on_bad_frame: OnBadFrame,
    /// Stop (cleanly) when this flag is set, e.g. by a Ctrl-C handler.
    #[arg(skip)]
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            dataset: None,
            synthetic: "room-orbit".into(),
            speed: 1.0,
            config: None,
            camera: None,
            localize_in: None,
            load_map: None,
            out: PathBuf::from("out/run"),
            frames: None,
            start: 0,
            learned: false,
            no_loop: false,
            coarse: false,
            async_mode: false,
            local_ba_thread: false,
            mapping_thread: false,
            rerun: None,
            on_bad_frame: OnBadFrame::Skip,
            stop: None,
        }
    }
}

/// An error with its causes, each said once (a cause whose text the message already holds is
/// left out).
pub fn describe_error(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

/// `--on-bad-frame`: what a run does with a frame whose image cannot be used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum OnBadFrame {
    /// Warn, mark the frame lost (`BadFrame` with its reason in timings.csv) and go on.
    #[default]
    Skip,
    /// End the run at the frame (exit status 1), after writing every output of the frames
    /// before it.
    Stop,
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct RunSummary {
    /// The printed summary.
    pub text: String,
    /// The same as JSON (`summary.json`).
    pub json: serde_json::Value,
    /// Whether the stop flag ended it early.
    pub interrupted: bool,
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Kitti,
    Euroc,
    Tum,
}

/// Where the images come from: a dataset on disk, or the synthetic renderer of `dkslam-data`.
enum Source<'a> {
    Dataset(Box<dyn Dataset>),
    Synthetic {
        seq: &'a Sequence,
        renderer: dkslam_data::synth::Renderer<'a>,
        ground_truth: Trajectory,
    },
}

impl Source<'_> {
    fn name(&self) -> String {
        match self {
            Self::Dataset(d) => d.name().to_string(),
            Self::Synthetic { seq, .. } => format!("synthetic/{}", seq.spec.preset.name()),
        }
    }
    fn camera(&self) -> PinholeCamera {
        match self {
            Self::Dataset(d) => *d.camera(),
            Self::Synthetic { seq, .. } => seq.camera,
        }
    }
    fn len(&self) -> usize {
        match self {
            Self::Dataset(d) => d.len(),
            Self::Synthetic { seq, .. } => seq.len(),
        }
    }
    /// Frame `i`: its index in the sequence, timestamp and image (or why the image cannot be
    /// read: the frame itself is still there).
    fn frame(&mut self, i: usize) -> Result<(u64, i64, Result<GrayImage>)> {
        match self {
            Self::Dataset(d) => {
                let f = d.frame(i).context("frame index past the end")?;
                let image = f.load_gray().with_context(|| format!("frame {i}"));
                Ok((f.index as u64, f.timestamp_ns, image))
            }
            Self::Synthetic { seq, renderer, .. } => Ok((
                i as u64,
                seq.timestamps_ns[i],
                Ok(seq.render_frame(renderer, i)),
            )),
        }
    }
    fn ground_truth(&self) -> Option<&Trajectory> {
        match self {
            Self::Dataset(d) => d.ground_truth(),
            Self::Synthetic { ground_truth, .. } => Some(ground_truth),
        }
    }
}

/// Opens `--dataset KIND PATH`; `camera` (from `--camera`), when given, is the one every reader
/// uses: a TUM folder whatever its name says, a KITTI folder without `calib.txt`, a EuRoC
/// folder without `sensor.yaml`.
fn open_dataset(v: &[String], camera: Option<PinholeCamera>) -> Result<Box<dyn Dataset>> {
    let [kind, path] = v else {
        bail!("--dataset needs KIND PATH");
    };
    let kind = match kind.to_ascii_lowercase().as_str() {
        "kitti" => Kind::Kitti,
        "euroc" => Kind::Euroc,
        "tum" => Kind::Tum,
        _ => bail!("--dataset: unknown kind `{kind}` (expected kitti, euroc or tum)"),
    };
    let path = PathBuf::from(path);
    if !path.is_dir() {
        bail!("--dataset: {} is not a folder", path.display());
    }
    Ok(match kind {
        Kind::Kitti => Box::new(
            KittiOdometry::open_with_camera(&path, camera)
                .with_context(|| format!("opening {}", path.display()))?,
        ),
        Kind::Euroc => Box::new(
            EurocMav::open_with_camera(&path, camera)
                .with_context(|| format!("opening {}", path.display()))?,
        ),
        Kind::Tum => Box::new(
            TumRgbd::open(&path, camera).with_context(|| format!("opening {}", path.display()))?,
        ),
    })
}

/// Runs a sequence end to end (see the module docs); progress goes to stderr.
///
/// # Errors
/// Unreadable configuration, dataset or image (the message names it), a failed write, and
/// internal SLAM errors.
pub fn run(opts: &RunOptions) -> Result<RunSummary> {
    let RunOptions {
        dataset,
        synthetic,
        speed,
        config,
        camera: camera_file,
        localize_in,
        load_map,
        out,
        frames,
        start: first,
        learned,
        no_loop,
        coarse,
        async_mode,
        local_ba_thread,
        mapping_thread,
        rerun,
        on_bad_frame,
        stop,
    } = opts;
    let (speed, frames, learned, no_loop, coarse) = (*speed, *frames, *learned, *no_loop, *coarse);
    let async_mode = *async_mode;
    let out = out.as_path();
    let mut cfg = match config {
        Some(p) => SlamConfig::from_file(p)?,
        None => SlamConfig::default(),
    };
    if learned {
        cfg.extractor.kind = ExtractorKind::Learned;
    }
    if no_loop {
        cfg.loop_closing.enabled = false;
    }
    if coarse {
        cfg.tracker.coarse_stage = true;
    }
    if async_mode || *local_ba_thread || *mapping_thread {
        // The flags make the run async and choose where keyframes are mapped; the file's
        // loop-thread choice stays.
        let (file_mapping, loop_thread) = cfg.threading.async_threads();
        let local_mapping = if *mapping_thread {
            dkslam::LocalMapping::MappingThread
        } else if *local_ba_thread && file_mapping == dkslam::LocalMapping::InPlace {
            dkslam::LocalMapping::LocalBaThread
        } else {
            file_mapping
        };
        cfg.threading = dkslam::Threading::Async {
            local_mapping,
            loop_thread,
        };
    }
    let concurrent_mapping = cfg.threading.local_mapping() == dkslam::LocalMapping::MappingThread;
    let local_ba_thread = cfg.threading.local_mapping() == dkslam::LocalMapping::LocalBaThread;
    // Sync mode always extracts on the caller's thread.
    let extraction_workers = if cfg.threading.mode() == dkslam::Mode::Async {
        cfg.extractor.extraction_workers()
    } else {
        1
    };
    // The camera of `--camera`, read first: every reader opens its folder with it.
    let user_camera = camera_file
        .as_ref()
        .map(|p| dkslam_data::calib::read_orbslam3_settings(p))
        .transpose()?;
    let seq;
    let textures;
    let mut data = match dataset {
        Some(d) => Source::Dataset(match (open_dataset(d, user_camera), camera_file) {
            (Ok(d), _) => d,
            (Err(e), Some(p)) => {
                return Err(e.context(format!("with the camera of {}", p.display())))
            }
            (Err(e), None) => return Err(e),
        }),
        None => {
            let preset: Preset = synthetic
                .parse()
                .map_err(|e| anyhow::anyhow!("--synthetic: {e}"))?;
            let mut spec = SequenceSpec::new(preset);
            spec.speed = speed;
            if preset == Preset::RoomOrbit {
                // Two orbits, so that the second one revisits the first.
                spec.frames = Some((2.0 * ROOM_ORBIT_FRAMES as f64 / speed).round() as usize);
            }
            seq = Sequence::new(&spec).context("the synthetic sequence")?;
            textures = seq.textures();
            Source::Synthetic {
                seq: &seq,
                renderer: seq.renderer(&textures),
                ground_truth: seq.ground_truth(),
            }
        }
    };
    let mut camera = data.camera();
    if let (Some(p), Some(c)) = (camera_file, user_camera) {
        if (c.width, c.height) != (camera.width, camera.height) {
            bail!(
                "{}: the camera is {}x{}, the images of {} are {}x{}",
                p.display(),
                c.width,
                c.height,
                data.name(),
                camera.width,
                camera.height
            );
        }
        camera = c;
    }
    let mut slam = match (localize_in, load_map) {
        (Some(_), Some(_)) => bail!("--localize-in and --load-map exclude each other"),
        (Some(map), None) => Slam::localize_in(cfg.clone(), camera, map)
            .with_context(|| format!("localisation in {}", map.display()))?,
        (None, Some(map)) => {
            let slam = Slam::load_map(map, cfg.clone())
                .with_context(|| format!("loading {}", map.display()))?;
            let c = slam.camera();
            if (c.width, c.height) != (camera.width, camera.height) {
                bail!(
                    "{}: the map's camera is {}x{}, the images of {} are {}x{}",
                    map.display(),
                    c.width,
                    c.height,
                    data.name(),
                    camera.width,
                    camera.height
                );
            }
            slam
        }
        (None, None) => Slam::new(cfg.clone(), camera)?,
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if let Some(path) = rerun {
        add_rerun_observer(&mut slam, path)?;
    }
    let first = *first;
    if first >= data.len() {
        bail!("--start {first}: {} has {} frames", data.name(), data.len());
    }
    let end = frames
        .map_or(data.len(), |f| first.saturating_add(f))
        .min(data.len());
    let n = end - first;
    eprintln!(
        "dkslam: {} ({n} frames, {}x{}), extractor {}, loop closing {}, {} mode{}{}",
        data.name(),
        camera.width,
        camera.height,
        slam.extractor_name(),
        if cfg.loop_closing.enabled {
            "on"
        } else {
            "off"
        },
        cfg.threading.mode().name(),
        if concurrent_mapping {
            " (local mapping on a mapping thread)"
        } else if local_ba_thread {
            " (local BA on a mapping thread)"
        } else {
            ""
        },
        if extraction_workers > 1 {
            format!(", {extraction_workers} extraction workers")
        } else {
            String::new()
        }
    );
    let timings_path = out.join("timings.csv");
    let mut timings = std::io::BufWriter::new(
        std::fs::File::create(&timings_path)
            .with_context(|| format!("creating {}", timings_path.display()))?,
    );
    writeln!(
        timings,
        "frame,timestamp_ns,state,keypoints,tracked,keyframe,extract_ms,init_ms,coarse_ms,fine_ms,local_map_ms,keyframe_ms,loop_ms,handover_ms,reason"
    )?;
    // The coarse stage's per-frame record (docs/benchmarks.md, "The coarse stage, frame by
    // frame").
    let mut coarse_csv = if cfg.tracker.coarse_stage {
        let path = out.join("coarse.csv");
        let mut w = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(w, "{}", outputs::COARSE_CSV_HEADER)?;
        Some(w)
    } else {
        None
    };
    let start = Instant::now();
    let mut index_of: BTreeMap<i64, u64> = BTreeMap::new();
    let mut tracked = 0usize;
    let mut inputs: Vec<(u64, i64)> = Vec::with_capacity(n);
    let mut interrupted = false;
    let mut done = 0usize;
    let mut last_reason = String::new();
    // The map's hand-overs with the mapping thread: (frames with one, total, longest).
    let mut handover = (0usize, std::time::Duration::ZERO, std::time::Duration::ZERO);
    let mut record = |o: &dkslam::FrameOutcome| -> Result<()> {
        tracked += usize::from(o.report.state.is_tracked());
        let h = o.report.times.handover;
        if !h.is_zero() {
            handover = (handover.0 + 1, handover.1 + h, handover.2.max(h));
        }
        let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
        let state = format!("{:?}", o.report.state);
        let kind = state.split(['(', ' ']).next().unwrap_or("");
        let reason = match o.report.weak {
            // A tracked frame's reason: a weak one says so.
            Some(inliers) => format!("Weak{{local_map_inliers:{inliers}}}"),
            None => csv_reason(&o.report.state),
        };
        writeln!(
            timings,
            "{},{},{kind},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{reason}",
            o.report.index,
            o.report.timestamp_ns,
            o.report.keypoints,
            o.report.tracked,
            o.report
                .keyframe
                .map(|k| k.0.to_string())
                .unwrap_or_default(),
            ms(o.report.times.extract),
            ms(o.report.times.init),
            ms(o.report.times.coarse),
            ms(o.report.times.fine),
            ms(o.report.times.local_map),
            ms(o.report.times.keyframe),
            ms(o.loop_time),
            ms(o.report.times.handover)
        )?;
        if let (Some(w), Some(c)) = (coarse_csv.as_mut(), &o.report.coarse) {
            writeln!(w, "{}", outputs::coarse_csv_row(o.report.index, kind, c))?;
        }
        // Say why frames are not tracked, once per change of reason (not of its figures).
        let key: String = reason.split(['{', ';']).next().unwrap_or("").to_string();
        if key != last_reason {
            if !reason.is_empty() {
                eprintln!("  frame {}: {kind}: {reason}", o.report.index);
            }
            last_reason = key;
        }
        if let Some(c) = &o.loop_closure {
            eprintln!(
                "  frame {}: loop closed, {} -> {} ({} matches, scale {:.3})",
                o.report.index, c.current, c.loop_keyframe, c.matches, c.correction.scale
            );
        }
        if let Some(g) = &o.global_ba_merged {
            eprintln!(
                "  frame {}: global BA merged ({} keyframes, {} landmarks)",
                o.report.index, g.keyframes, g.landmarks
            );
        }
        done += 1;
        if done.is_multiple_of(50) || done == n {
            let fps = done as f64 / start.elapsed().as_secs_f64();
            eprintln!(
                "  {done}/{n} frames, {fps:.1} frames/s, {kind}, {} keyframes, {} landmarks, {} loops{}",
                o.map_keyframes,
                o.map_landmarks,
                o.loops_closed,
                match o.archived_maps {
                    0 => String::new(),
                    1 => ", 1 earlier map".to_string(),
                    k => format!(", {k} earlier maps"),
                }
            );
        }
        Ok(())
    };
    let stopped = || {
        stop.as_ref()
            .is_some_and(|s| s.load(std::sync::atomic::Ordering::SeqCst))
    };
    // One loop for both modes: sync processes each frame before the next is read, async
    // hands it over and records the outcomes as they come back.
    enum Driver {
        Sync(Box<Slam>),
        Async(dkslam::AsyncSlam),
    }
    let mut driver = if cfg.threading.mode() == dkslam::Mode::Async {
        Driver::Async(dkslam::AsyncSlam::from_slam(slam)?)
    } else {
        Driver::Sync(Box::new(slam))
    };
    let mut submit_error = None;
    let (width, height) = (camera.width, camera.height);
    // `--on-bad-frame stop`: the frame that ended the run, and why.
    let mut bad_stop: Option<String> = None;
    let mut skipped = 0usize;
    for k in first..end {
        if stopped() {
            eprintln!(
                "dkslam: interrupted after {} frames; writing what there is",
                k - first
            );
            interrupted = true;
            break;
        }
        let (frame_index, timestamp_ns, image) = data.frame(k)?;
        let image = image.and_then(|im| {
            if im.dimensions() == (width, height) {
                Ok(im)
            } else {
                bail!(
                    "frame {k}: image is {}x{}, the camera is {width}x{height}",
                    im.width(),
                    im.height()
                )
            }
        });
        let image = match image {
            Ok(im) => im,
            Err(e) if *on_bad_frame == OnBadFrame::Stop => {
                bad_stop = Some(describe_error(&e));
                break;
            }
            Err(e) => {
                let reason = describe_error(&e);
                eprintln!("dkslam: warning: {reason}: skipped, marked lost (--on-bad-frame stop ends the run at such a frame)");
                skipped += 1;
                index_of.insert(timestamp_ns, frame_index);
                inputs.push((frame_index, timestamp_ns));
                match &mut driver {
                    Driver::Sync(slam) => record(&slam.skip_frame(timestamp_ns, &reason)?)?,
                    Driver::Async(run) => {
                        if let Err(e) = run.skip_frame(timestamp_ns, &reason) {
                            submit_error = Some(e);
                            break;
                        }
                    }
                }
                continue;
            }
        };
        match &mut driver {
            Driver::Sync(slam) => {
                let o = slam.process(&image, timestamp_ns)?;
                index_of.insert(timestamp_ns, frame_index);
                inputs.push((frame_index, timestamp_ns));
                record(&o)?;
            }
            Driver::Async(run) => {
                index_of.insert(timestamp_ns, frame_index);
                inputs.push((frame_index, timestamp_ns));
                if let Err(e) = run.submit(image, timestamp_ns) {
                    // A stopped pipeline says why through finish(), below.
                    submit_error = Some(e);
                    break;
                }
                while let Some(o) = run.try_recv() {
                    record(&o?)?;
                }
            }
        }
    }
    let slam = match driver {
        Driver::Sync(slam) => *slam,
        Driver::Async(run) => {
            let (slam, rest) = run.finish()?;
            if let Some(e) = submit_error {
                return Err(e.into());
            }
            for o in &rest {
                record(o)?;
            }
            slam
        }
    };
    timings.flush()?;
    if let Some(w) = coarse_csv.as_mut() {
        w.flush()?;
    }
    let n = inputs.len();
    let wall = start.elapsed().as_secs_f64();
    // Trajectories: the final map's frames (earlier maps are in other coordinate frames).
    let poses = indexed_poses(slam.trajectory(), &index_of);
    let est = to_trajectory(&poses);
    write_trajectory(&out.join("trajectory_tum.txt"), &est, TrajectoryFormat::Tum)?;
    // KITTI: one line per input frame, as kitti-odom-eval and evo's `kitti` mode expect; a frame
    // without a pose in the final map (untracked, or in an earlier map) repeats the previous
    // pose (the first pose for frames before it). TUM: tracked frames only, with timestamps.
    // Without any pose (nothing tracked) the file is written empty: there is no pose to
    // repeat, and a made-up one would be scored as if it had been estimated.
    let by_index: BTreeMap<u64, Se3> = poses.iter().map(|&(i, _, p)| (i, p)).collect();
    let mut every = Vec::with_capacity(n);
    if let Some(&first) = by_index.values().next() {
        let mut last = first;
        for &(i, t) in &inputs {
            if let Some(p) = by_index.get(&i) {
                last = *p;
            }
            every.push((i, t, last));
        }
    }
    let mut kitti = to_trajectory(&every);
    kitti.explicit_frames = false;
    write_trajectory(
        &out.join("trajectory_kitti.txt"),
        &kitti,
        TrajectoryFormat::Kitti,
    )?;
    let kfs = indexed_poses(
        slam.keyframe_trajectory()
            .into_iter()
            .map(|(t, p)| (t, Some(p))),
        &index_of,
    );
    write_trajectory(
        &out.join("keyframes_tum.txt"),
        &to_trajectory(&kfs),
        TrajectoryFormat::Tum,
    )?;
    // The ground truth beside the estimate, for evo (`evo_ape tum groundtruth_tum.txt
    // trajectory_tum.txt -as`), above all for the synthetic sequences, which have no file.
    if let Some(gt) = data.ground_truth().filter(|g| g.has_timestamps()) {
        write_trajectory(&out.join("groundtruth_tum.txt"), gt, TrajectoryFormat::Tum)?;
    }
    slam.save_map(&out.join("map.dkmap"))?;
    let earlier = write_earlier_maps(out, slam.archived_maps(), &index_of)?;
    let mut summary = format!(
        "sequence {}\nframes {n}{}\ntracked {tracked} ({:.1} %)\nmaps {}\nframes in the final map {}\nkeyframes {}\nlandmarks {}\nloops {}\nwall {:.1} s ({:.2} frames/s)\n",
        data.name(),
        if skipped > 0 {
            format!(" ({skipped} with an unusable image, skipped)")
        } else {
            String::new()
        },
        100.0 * tracked as f64 / n.max(1) as f64,
        slam.archived_maps().len() + 1,
        poses.len(),
        slam.map().num_keyframes(),
        slam.map().num_landmarks(),
        slam.loops().len(),
        wall,
        n as f64 / wall.max(1e-9)
    );
    let mut json = serde_json::json!({
        "sequence": data.name(),
        "extractor": slam.extractor_name(),
        "loop_closing": cfg.loop_closing.enabled,
        "coarse_stage": cfg.tracker.coarse_stage,
        "mode": cfg.threading.mode().name(),
        "local_ba_thread": local_ba_thread,
        "mapping_thread": concurrent_mapping,
        "extraction_workers": extraction_workers,
        "frames": n,
        "tracked": tracked,
        "bad_frames_skipped": skipped,
        "maps": slam.archived_maps().len() + 1,
        "final_map_frames": poses.len(),
        "earlier_map_frames": earlier,
        "keyframes": slam.map().num_keyframes(),
        "landmarks": slam.map().num_landmarks(),
        "loops": slam.loops().len(),
        "wall_s": wall,
        "frames_per_s": n as f64 / wall.max(1e-9),
        "map_handover": {
            "frames": handover.0,
            "total_ms": handover.1.as_secs_f64() * 1e3,
            "longest_ms": handover.2.as_secs_f64() * 1e3,
        },
        "bow_upkeep": outputs::bow_upkeep_json(&slam),
    });
    if earlier.iter().any(|&f| f > 0) {
        summary.push_str(&format!(
            "frames in earlier maps {} (their own coordinate frames: earlier_maps/)\n",
            earlier.iter().sum::<usize>()
        ));
    }
    if data.ground_truth().is_some() && est.is_empty() {
        summary.push_str("ATE: the final map has no tracked frame to evaluate\n");
    } else if let Some(gt) = data.ground_truth() {
        let pairs = associate(gt, &est, Association::Frame);
        let pairs = if gt.has_timestamps() {
            associate(gt, &est, Association::default())
        } else {
            pairs
        };
        match pairs.and_then(|p| ate(&p, Some(AlignmentKind::Sim3))) {
            Ok(a) => {
                json["ate_sim3_m"] = a.stats.rmse.into();
                json["ate_poses"] = a.errors.len().into();
                summary.push_str(&format!(
                    "ATE Sim(3) rmse {:.4} m over {} poses (scale {:.4})\n",
                    a.stats.rmse,
                    a.errors.len(),
                    a.scale
                ))
            }
            Err(e) => summary.push_str(&format!("ATE: {e}\n")),
        }
        if data.name().starts_with("kitti") {
            match kitti_odometry(gt, &est, Some(AlignmentKind::Sim3)) {
                Ok(k) if !k.segments.is_empty() => {
                    json["t_rel_percent"] = k.t_rel_percent.into();
                    json["r_rel_deg_per_100m"] = k.r_rel_deg_per_100m.into();
                    summary.push_str(&format!(
                        "KITTI t_rel {:.3} %, r_rel {:.3} deg/100 m ({} segments)\n",
                        k.t_rel_percent,
                        k.r_rel_deg_per_100m,
                        k.segments.len()
                    ))
                }
                Ok(_) => {
                    summary.push_str("KITTI t_rel/r_rel: the path is shorter than 100 m\n");
                    let short = &SHORT_SEGMENT_LENGTHS_M;
                    if let Ok(k) =
                        kitti_odometry_lengths(gt, &est, Some(AlignmentKind::Sim3), short)
                    {
                        if !k.segments.is_empty() {
                            json["short_segments_t_rel_percent"] = k.t_rel_percent.into();
                            json["short_segments_r_rel_deg_per_100m"] = k.r_rel_deg_per_100m.into();
                            summary.push_str(&format!(
                                "drift over 10-50 m segments: t_rel {:.3} %, r_rel {:.3} deg/100 m \
                                 ({} segments; not comparable with the devkit's 100-800 m)\n",
                                k.t_rel_percent,
                                k.r_rel_deg_per_100m,
                                k.segments.len()
                            ));
                        }
                    }
                }
                Err(e) => summary.push_str(&format!("KITTI t_rel/r_rel: {e}\n")),
            }
        }
    }
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .with_context(|| format!("writing {}", out.join("summary.json").display()))?;
    std::fs::write(out.join("summary.txt"), &summary)
        .with_context(|| format!("writing {}", out.join("summary.txt").display()))?;
    eprintln!("wrote {}", out.display());
    if let Some(reason) = bad_stop {
        bail!(
            "{reason} (--on-bad-frame stop: the run ended there; the outputs of the {n} frames \
             before it are written in {})",
            out.display()
        );
    }
    Ok(RunSummary {
        text: summary,
        json,
        interrupted,
    })
}

#[cfg(feature = "rerun")]
fn add_rerun_observer(slam: &mut Slam, path: &std::path::Path) -> Result<()> {
    let camera = *slam.camera();
    let observer = dkslam::RerunObserver::create(path, &camera, 1)?;
    slam.add_observer(Box::new(observer));
    Ok(())
}

#[cfg(not(feature = "rerun"))]
fn add_rerun_observer(_slam: &mut Slam, path: &std::path::Path) -> Result<()> {
    bail!(
        "--rerun {}: this dkslam was built without the `rerun` feature (cargo run --release -p dkslam-cli --features rerun -- run ...)",
        path.display()
    )
}

/// The reason a frame was not tracked, one CSV field: the `Debug` form of the state's reason
/// with spaces removed and commas replaced by `;` (for example
/// `TwoView(LowParallax{model:Homography;parallax_deg:0.41})`). Empty for tracked frames.
fn csv_reason(state: &dkslam_track::TrackingState) -> String {
    use dkslam_track::TrackingState;
    if let TrackingState::Lost(dkslam_track::LostReason::BadFrame { reason }) = state {
        // The reader's message as it is, in one field.
        let r: String = reason
            .chars()
            .map(|c| match c {
                ',' => ';',
                '"' | '\n' | '\r' => ' ',
                c => c,
            })
            .collect();
        return format!("BadFrame: {r}");
    }
    let reason = match state {
        TrackingState::NotInitialised(s) => format!("{s:?}"),
        TrackingState::Lost(r) => format!("{r:?}"),
        TrackingState::Initialised | TrackingState::Ok => String::new(),
    };
    reason
        .chars()
        .filter(|c| !c.is_whitespace())
        .map(|c| if c == ',' { ';' } else { c })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::csv_reason;
    use dkslam_track::{InitStatus, LostReason, TrackingState};

    #[test]
    fn the_reason_column_is_one_csv_field() {
        assert_eq!(csv_reason(&TrackingState::Ok), "");
        assert_eq!(csv_reason(&TrackingState::Initialised), "");
        assert_eq!(
            csv_reason(&TrackingState::NotInitialised(InitStatus::TooFewMatches {
                matches: 40,
                required: 100
            })),
            "TooFewMatches{matches:40;required:100}"
        );
        assert_eq!(
            csv_reason(&TrackingState::Lost(LostReason::StillLost)),
            "StillLost"
        );
    }
}
