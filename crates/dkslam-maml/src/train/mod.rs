//! Training runs: the detector and joint stages with checkpoints and resume, the CSV log and
//! loss plot, and the label stage (homographic adaptation into a pool).
//!
//! A run folder holds `config.toml` (the configuration as run), `log.csv`, `losses.png`,
//! `checkpoints/step-NNNNNNN.{safetensors,optim.bpk,json}` (weights, optimiser state, and the
//! step with the data generator's state; the JSON is written last and marks a complete
//! checkpoint), and at the end `final.safetensors` and `model.onnx`.
//!
//! Resuming loads the newest complete checkpoint and continues exactly as an uninterrupted run
//! would: weights, optimiser moments and the data generator are restored, and log rows after
//! the checkpoint are dropped (they are recomputed).

use std::fs;
use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer, SgdConfig};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::adaptation::{homographic_adaptation, Map};
use crate::config::{DataSource, InnerStart, OuterOptimizer, Stage, TaskBy, TrainConfig};
use crate::data::{self, make_pair, shapes_sample, ImageSource, Labelled, Pair, PairParams, Pool};
use crate::loss::{
    cell_labels, descriptor_loss, detector_loss, hardest_negative_loss, DescriptorLossParams,
    HardNegativeParams, LossTerms,
};
use crate::maml::{fomaml_iteration, plain_step, InnerLoop};
use crate::model::KeypointNet;
use crate::rng::Rng;
use crate::shapes::ShapesParams;
use crate::TrainError;

mod log;
#[allow(unused_imports)]
pub use log::*;
mod label;
#[allow(unused_imports)]
pub use label::*;
#[cfg(test)]
mod tests;

/// State saved next to each checkpoint's weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct CheckpointState {
    /// Completed steps.
    step: usize,
    /// The data generator's state.
    rng: u64,
    /// The run's name, checked on resume.
    name: String,
    /// The architecture, checked on resume.
    architecture: String,
    /// Whether `theta_a` was saved (MAML with `inner_start = "once"`).
    theta_a: bool,
}

/// One row of the log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogRow {
    /// Step at the end of the logged window.
    pub step: usize,
    /// Mean loss terms over the window.
    pub terms: LossTerms,
    /// Wall seconds per step over the window.
    pub seconds_per_step: f64,
}

/// Share of cells without a keypoint a fresh network starts from (typical of the shapes and of
/// pseudo-labelled images at 160x120).
pub const DUSTBIN_PRIOR: f64 = 0.92;

const LOG_HEADER: &str = "step,lp,lwp,ld,total,seconds_per_step,ldh";

enum StageData {
    Shapes(ShapesParams),
    /// One pool per environment (a `pool` source is one environment).
    Pool(Vec<Pool>, PairParams),
}

/// An image drawn uniformly over all items of pools of `sizes` items: `(pool, item)`.
fn draw_item(sizes: &[usize], rng: &mut Rng) -> (usize, usize) {
    let total: usize = sizes.iter().sum();
    let mut k = rng.below(total);
    for (i, &n) in sizes.iter().enumerate() {
        if k < n {
            return (i, k);
        }
        k -= n;
    }
    (sizes.len() - 1, 0)
}

/// The `(pool, item)` images of one step's batch over pools of `sizes` items. With MAML tasks
/// by environment: the support images of every task, then their query images (the order in
/// which the batch is split into tasks), each task from one pool, chosen with probability
/// proportional to its size. Otherwise images uniformly over all items; with one pool this is
/// the original draw, so that runs from before environments resume identically.
fn draw_batch(
    sizes: &[usize],
    batch: usize,
    maml: Option<&crate::config::MamlConfig>,
    rng: &mut Rng,
) -> Vec<(usize, usize)> {
    match maml {
        Some(mc) if mc.task_by == TaskBy::Environment => {
            let per = (batch / 2 / mc.tasks).max(1);
            let envs: Vec<usize> = (0..mc.tasks).map(|_| draw_item(sizes, rng).0).collect();
            let mut picks = Vec::with_capacity(batch);
            for _half in 0..2 {
                for &e in &envs {
                    for _ in 0..per {
                        picks.push((e, rng.below(sizes[e])));
                    }
                }
            }
            picks
        }
        _ if sizes.len() == 1 => (0..batch).map(|_| (0, rng.below(sizes[0]))).collect(),
        _ => (0..batch).map(|_| draw_item(sizes, rng)).collect(),
    }
}

/// A detector or joint training run.
pub struct Trainer {
    cfg: TrainConfig,
    device: Device,
    model: KeypointNet,
    theta_a: Option<KeypointNet>,
    optim: ModuleOptimizer,
    rng: Rng,
    step: usize,
    data: StageData,
    log: Vec<LogRow>,
    window: Vec<LossTerms>,
    window_start: Instant,
    quiet: bool,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("name", &self.cfg.name)
            .field("step", &self.step)
            .finish_non_exhaustive()
    }
}

fn ckpt_dir(out: &Path) -> PathBuf {
    out.join("checkpoints")
}

fn ckpt_stem(out: &Path, step: usize) -> PathBuf {
    ckpt_dir(out).join(format!("step-{step:07}"))
}

fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    let mut s = stem.as_os_str().to_os_string();
    s.push(ext);
    PathBuf::from(s)
}

/// Complete checkpoints of a run folder (those with their JSON), oldest first.
pub fn checkpoints(out: &Path) -> Vec<(usize, PathBuf)> {
    let mut v = Vec::new();
    if let Ok(entries) = fs::read_dir(ckpt_dir(out)) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(n) = name
                .strip_prefix("step-")
                .and_then(|r| r.strip_suffix(".json"))
            {
                if let Ok(step) = n.parse() {
                    v.push((step, ckpt_stem(out, step)));
                }
            }
        }
    }
    v.sort();
    v
}

/// Saves `net` (its inference copy, so BatchNorm statistics are current) as safetensors.
///
/// # Errors
/// The store's error, naming the file.
pub fn save_weights(net: &KeypointNet, path: &Path) -> Result<(), TrainError> {
    let tmp = with_ext(path, ".tmp");
    let mut store = SafetensorsStore::from_file(&tmp).overwrite(true);
    net.valid()
        .save_into(&mut store)
        .map_err(|e| TrainError::Store(format!("{}: {e}", path.display())))?;
    fs::rename(&tmp, path).map_err(|e| TrainError::io(path, e))
}

/// Loads weights saved by [`save_weights`] into `net`.
///
/// # Errors
/// A missing or unreadable file, or weights that do not fit the architecture.
pub fn load_weights(net: KeypointNet, path: &Path) -> Result<KeypointNet, TrainError> {
    if !path.is_file() {
        return Err(TrainError::Store(format!(
            "{}: no such checkpoint",
            path.display()
        )));
    }
    let mut net = net;
    let mut store = SafetensorsStore::from_file(path);
    let result = net
        .load_from(&mut store)
        .map_err(|e| TrainError::Store(format!("{}: {e}", path.display())))?;
    if !result.missing.is_empty() || !result.errors.is_empty() {
        return Err(TrainError::Store(format!(
            "{}: does not fit this architecture (missing {:?}, errors {:?})",
            path.display(),
            result.missing,
            result.errors
        )));
    }
    Ok(net)
}

impl Trainer {
    /// A run of `cfg` (a detector or joint stage). With `resume`, continues from the newest
    /// complete checkpoint in the output folder; without it, refuses an output folder that
    /// already has checkpoints (nothing written is overwritten).
    ///
    /// # Errors
    /// A wrong stage, unreadable data or checkpoints, or an occupied output folder.
    pub fn new(cfg: TrainConfig, resume: bool) -> Result<Self, TrainError> {
        let device = Device::flex().autodiff();
        Self::with_device(cfg, resume, device)
    }

    /// As [`Trainer::new`] on `device` (an autodiff device).
    ///
    /// # Errors
    /// As [`Trainer::new`].
    pub fn with_device(cfg: TrainConfig, resume: bool, device: Device) -> Result<Self, TrainError> {
        let Some(schedule) = cfg.schedule.clone() else {
            return Err(TrainError::Data(
                "the configuration has no [schedule]".into(),
            ));
        };
        let _ = schedule;
        let data =
            match (&cfg.stage, &cfg.data.source, cfg.data.source.pool_paths()) {
                (
                    Stage::Detector,
                    DataSource::Shapes {
                        blur_sigma,
                        noise_sigma,
                    },
                    _,
                ) => StageData::Shapes(ShapesParams {
                    width: cfg.data.width as u32,
                    height: cfg.data.height as u32,
                    blur_sigma: *blur_sigma,
                    noise_sigma: *noise_sigma,
                }),
                (Stage::Joint, _, Some(paths)) => StageData::Pool(
                    paths
                        .iter()
                        .map(|p| Pool::load(p, cfg.data.width, cfg.data.height))
                        .collect::<Result<Vec<_>, _>>()?,
                    PairParams {
                        homography: cfg.homography.params(),
                        negatives: cfg.loss.negatives,
                        negative_distance: (
                            cfg.loss.negative_distance[0],
                            cfg.loss.negative_distance[1],
                        ),
                        max_pairs: cfg.loss.max_pairs,
                        augment: cfg.data.augment,
                    },
                ),
                _ => return Err(TrainError::Data(
                    "only the detector and joint stages train (see `label` for the label stage)"
                        .into(),
                )),
            };
        let arch = cfg.arch();
        device.seed(cfg.seed);
        // A fresh network starts from the prior of typical labels (see `DUSTBIN_PRIOR`).
        let mut model = KeypointNet::new(arch, &device)
            .with_dustbin_prior(DUSTBIN_PRIOR)
            .with_stable_ids();
        let mut optim = Self::optimizer(&cfg);
        let mut rng = Rng::new(cfg.seed ^ 0xDA7A);
        let mut step = 0;
        let mut theta_a = None;
        let mut log = Vec::new();
        let existing = checkpoints(&cfg.output);
        if let (true, Some((_, stem))) = (resume, existing.last()) {
            let json = with_ext(stem, ".json");
            let text = fs::read_to_string(&json).map_err(|e| TrainError::io(&json, e))?;
            let state: CheckpointState =
                serde_json::from_str(&text).map_err(|e| TrainError::Format {
                    path: json.clone(),
                    line: e.line(),
                    message: e.to_string(),
                })?;
            if state.name != cfg.name || state.architecture != cfg.architecture {
                return Err(TrainError::Data(format!(
                    "{}: the checkpoint belongs to run {:?} ({}), not {:?} ({})",
                    json.display(),
                    state.name,
                    state.architecture,
                    cfg.name,
                    cfg.architecture
                )));
            }
            model = load_weights(model, &with_ext(stem, ".safetensors"))?;
            let opt_path = with_ext(stem, ".optim.bpk");
            optim = optim
                .load(&opt_path)
                .map_err(|e| TrainError::Store(format!("{}: {e:?}", opt_path.display())))?;
            if state.theta_a {
                // theta_a shares theta_b's BatchNorm statistics (a clone shares them, and the
                // two files hold the same values), so start from a clone and load its weights.
                let a = model.clone();
                theta_a = Some(load_weights(a, &with_ext(stem, ".theta_a.safetensors"))?);
            }
            step = state.step;
            rng = Rng::new(state.rng);
            log = read_log(&cfg.output.join("log.csv"))?
                .into_iter()
                .filter(|r| r.step <= step)
                .collect();
        } else if !existing.is_empty() {
            return Err(TrainError::Data(format!(
                "{} already holds checkpoints of a run: pass --resume to continue it, or choose \
                 another `output`",
                cfg.output.display()
            )));
        } else if let Some(init) = &cfg.init {
            model = load_weights(model, init)?;
        }
        fs::create_dir_all(ckpt_dir(&cfg.output))
            .map_err(|e| TrainError::io(&ckpt_dir(&cfg.output), e))?;
        let text = toml::to_string(&cfg).map_err(|e| TrainError::Data(e.to_string()))?;
        let cfg_path = cfg.output.join("config.toml");
        fs::write(&cfg_path, text).map_err(|e| TrainError::io(&cfg_path, e))?;
        write_log(&cfg.output.join("log.csv"), &log)?;
        Ok(Self {
            cfg,
            device,
            model,
            theta_a,
            optim,
            rng,
            step,
            data,
            log,
            window: Vec::new(),
            window_start: Instant::now(),
            quiet: false,
        })
    }

    fn optimizer(cfg: &TrainConfig) -> ModuleOptimizer {
        match &cfg.maml {
            Some(m) if m.enabled && m.outer_optimizer == OuterOptimizer::Sgd => {
                SgdConfig::new().init()
            }
            _ => AdamConfig::new().init(),
        }
    }

    /// No progress output.
    pub fn quiet(mut self) -> Self {
        self.quiet = true;
        self
    }

    /// Completed steps.
    pub fn step(&self) -> usize {
        self.step
    }

    /// The network (`theta_b` for MAML).
    pub fn model(&self) -> &KeypointNet {
        &self.model
    }

    /// The log rows so far.
    pub fn log(&self) -> &[LogRow] {
        &self.log
    }

    /// The configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    fn schedule(&self) -> crate::config::ScheduleConfig {
        self.cfg
            .schedule
            .clone()
            .unwrap_or(crate::config::ScheduleConfig {
                steps: 0,
                batch: 1,
                lr: 1e-3,
                checkpoint_every: 1,
                log_every: 1,
                keep_checkpoints: 1,
                lr_milestones: Vec::new(),
                lr_gamma: 1.0,
            })
    }

    /// Trains up to step `until` (default: the configured steps), with checkpoints, log rows
    /// and progress; at the configured end also writes `final.safetensors` and `model.onnx`.
    ///
    /// # Errors
    /// Failing checkpoint or log writes.
    pub fn train(&mut self, until: Option<usize>) -> Result<(), TrainError> {
        let s = self.schedule();
        let end = until.unwrap_or(s.steps).min(s.steps);
        let started = Instant::now();
        let first = self.step;
        self.window_start = Instant::now();
        while self.step < end {
            let terms = self.one_step();
            if !terms.total.is_finite() {
                return Err(TrainError::Diverged {
                    step: self.step,
                    terms: format!("{terms:?}"),
                });
            }
            self.window.push(terms);
            self.step += 1;
            if self.step.is_multiple_of(s.log_every) || self.step == end {
                let n = self.window.len().max(1);
                let row = LogRow {
                    step: self.step,
                    terms: LossTerms::mean(&self.window),
                    seconds_per_step: self.window_start.elapsed().as_secs_f64() / n as f64,
                };
                self.window.clear();
                self.window_start = Instant::now();
                append_log(&self.cfg.output.join("log.csv"), &row)?;
                self.log.push(row);
                self.progress(&row, end, first, started);
            }
            if self.step.is_multiple_of(s.checkpoint_every) || self.step == end {
                self.checkpoint()?;
            }
        }
        if !self.quiet && std::io::stderr().is_terminal() {
            eprintln!();
        }
        if self.step >= s.steps {
            self.finish()?;
        }
        Ok(())
    }

    fn progress(&self, row: &LogRow, end: usize, first: usize, started: Instant) {
        if self.quiet {
            return;
        }
        let done = (self.step - first).max(1) as f64;
        let eta = started.elapsed().as_secs_f64() / done * (end - self.step) as f64;
        let t = row.terms;
        let line = format!(
            "[{}] step {}/{} ({:.0}%)  total {:.4}  lp {:.4}  lwp {:.4}  ld {:.4}  {:.2} s/step  eta {}",
            self.cfg.name,
            self.step,
            end,
            100.0 * self.step as f64 / end.max(1) as f64,
            t.total,
            t.lp,
            t.lwp,
            t.ld,
            row.seconds_per_step,
            hms(eta)
        );
        if std::io::stderr().is_terminal() {
            eprint!("\r{line}   ");
        } else {
            eprintln!("{line}");
        }
    }

    /// One training step (one outer iteration for MAML); returns the mean loss terms (of the
    /// query sets for MAML).
    fn one_step(&mut self) -> LossTerms {
        let s = self.schedule();
        let lr = s.lr_at(self.step);
        let loss_cfg = self.cfg.loss.clone();
        let dparams = DescriptorLossParams {
            margin: loss_cfg.margin,
            max_pairs: loss_cfg.max_pairs,
        };
        let lambda = loss_cfg.lambda;
        let hard = (loss_cfg.hard_negative_weight > 0.0).then_some((
            loss_cfg.hard_negative_weight,
            HardNegativeParams {
                margin: loss_cfg.hard_margin,
                max_pairs: loss_cfg.max_pairs,
                min_distance: loss_cfg.hard_min_distance,
                across_images: loss_cfg.hard_across_images,
            },
        ));
        match &self.data {
            StageData::Shapes(params) => {
                let batch: Vec<Labelled> = (0..s.batch)
                    .map(|_| shapes_sample(params, &mut self.rng))
                    .collect();
                let labels: Vec<Vec<u32>> = batch
                    .iter()
                    .map(|b| {
                        cell_labels(&b.keypoints, b.image.width, b.image.height, &mut self.rng)
                    })
                    .collect();
                let device = self.device.clone();
                let model = self.model.clone();
                let (model, terms) = plain_step(model, &mut self.optim, lr, &(batch, labels), {
                    move |m: &KeypointNet, (batch, labels): &(Vec<Labelled>, Vec<Vec<u32>>)| {
                        let maps: Vec<&Map> = batch.iter().map(|b| &b.image).collect();
                        let (semi, _) = m.forward(data::stack(&maps, &device));
                        let l = detector_loss(semi, labels);
                        let lp = scalar(&l);
                        (
                            l,
                            LossTerms {
                                lp,
                                total: lp,
                                ..LossTerms::default()
                            },
                        )
                    }
                });
                self.model = model;
                terms
            }
            StageData::Pool(pools, pp) => {
                let maml = self.cfg.maml.clone().filter(|m| m.enabled);
                let sizes: Vec<usize> = pools.iter().map(|p| p.items.len()).collect();
                let picks = draw_batch(&sizes, s.batch, maml.as_ref(), &mut self.rng);
                let pairs: Vec<(Pair, Vec<u32>, Vec<u32>)> = picks
                    .into_iter()
                    .map(|(e, i)| {
                        let item = &pools[e].items[i];
                        let p = make_pair(item, pp, &mut self.rng);
                        let (w, h) = (p.image.width, p.image.height);
                        let l = cell_labels(&p.keypoints, w, h, &mut self.rng);
                        let lw = cell_labels(&p.warped_keypoints, w, h, &mut self.rng);
                        (p, l, lw)
                    })
                    .collect();
                let device = self.device.clone();
                let loss = move |m: &KeypointNet, batch: &[(Pair, Vec<u32>, Vec<u32>)]| {
                    joint_loss(m, batch, lambda, &dparams, hard.as_ref(), &device)
                };
                match maml {
                    None => {
                        let model = self.model.clone();
                        let (model, terms) =
                            plain_step(model, &mut self.optim, lr, &pairs, |m, b| loss(m, b));
                        self.model = model;
                        terms
                    }
                    Some(mc) => {
                        let half = pairs.len() / 2;
                        let per = (half / mc.tasks).max(1);
                        let (support, query) = pairs.split_at(half);
                        let tasks: Vec<(&[_], &[_])> =
                            support.chunks(per).zip(query.chunks(per)).collect();
                        let inner = InnerLoop {
                            steps: mc.inner_steps,
                            lr: mc.inner_lr,
                            start: mc.inner_start,
                        };
                        let theta_a = if mc.inner_start == InnerStart::Once {
                            Some(self.theta_a.take().unwrap_or_else(|| self.model.clone()))
                        } else {
                            None
                        };
                        let model = self.model.clone();
                        let (model, theta_a, logs) = fomaml_iteration(
                            model,
                            theta_a,
                            &mut self.optim,
                            lr,
                            &inner,
                            &tasks,
                            |m, b: &&[_]| loss(m, b),
                        );
                        self.model = model;
                        self.theta_a = theta_a;
                        LossTerms::mean(&logs)
                    }
                }
            }
        }
    }

    /// Writes a checkpoint of the current step, the plot, and prunes old checkpoints.
    ///
    /// # Errors
    /// Failing writes.
    pub fn checkpoint(&mut self) -> Result<(), TrainError> {
        let out = self.cfg.output.clone();
        let stem = ckpt_stem(&out, self.step);
        save_weights(&self.model, &with_ext(&stem, ".safetensors"))?;
        let opt = with_ext(&stem, ".optim.bpk");
        self.optim
            .save(&opt)
            .map_err(|e| TrainError::Store(format!("{}: {e:?}", opt.display())))?;
        if let Some(a) = &self.theta_a {
            save_weights(a, &with_ext(&stem, ".theta_a.safetensors"))?;
        }
        let state = CheckpointState {
            step: self.step,
            rng: self.rng.state(),
            name: self.cfg.name.clone(),
            architecture: self.cfg.architecture.clone(),
            theta_a: self.theta_a.is_some(),
        };
        let json = with_ext(&stem, ".json");
        let text =
            serde_json::to_string_pretty(&state).map_err(|e| TrainError::Data(e.to_string()))?;
        dkslam_data::write_atomic(&json, text.as_bytes())
            .map_err(|e| TrainError::Data(e.to_string()))?;
        let keep = self.schedule().keep_checkpoints;
        let all = checkpoints(&out);
        for (_, old) in all.iter().take(all.len().saturating_sub(keep)) {
            // The JSON first: a half-deleted checkpoint is then no longer "complete".
            for ext in [
                ".json",
                ".safetensors",
                ".optim.bpk",
                ".theta_a.safetensors",
            ] {
                let _ = fs::remove_file(with_ext(old, ext));
            }
        }
        if let Err(e) = crate::plot::plot_losses(&out.join("losses.png"), &self.cfg.name, &self.log)
        {
            eprintln!("warning: loss plot not written: {e}");
        }
        Ok(())
    }

    /// Writes `final.safetensors` and `model.onnx`.
    fn finish(&mut self) -> Result<(), TrainError> {
        let out = self.cfg.output.clone();
        save_weights(&self.model, &out.join("final.safetensors"))?;
        let run = format!("{}(step={})", self.cfg.name, self.step);
        let (bytes, _) = crate::export::export_onnx(&self.model.valid(), self.cfg.arch(), &run)
            .map_err(TrainError::Data)?;
        dkslam_data::write_atomic(&out.join("model.onnx"), &bytes)
            .map_err(|e| TrainError::Data(e.to_string()))?;
        Ok(())
    }
}

fn scalar(t: &Tensor<1>) -> f32 {
    t.clone()
        .into_data()
        .try_to_vec::<f32>()
        .ok()
        .and_then(|v| v.first().copied())
        .unwrap_or(f32::NAN)
}

/// `L_all` of a batch of pairs: one forward of the images and their warps together; with
/// `hard = Some((weight, params))` the hardest-negative term is added to `L_d` with `weight`.
pub fn joint_loss(
    m: &KeypointNet,
    batch: &[(Pair, Vec<u32>, Vec<u32>)],
    lambda: f64,
    dparams: &DescriptorLossParams,
    hard: Option<&(f64, HardNegativeParams)>,
    device: &Device,
) -> (Tensor<1>, LossTerms) {
    let k = batch.len();
    let maps: Vec<&Map> = batch
        .iter()
        .map(|b| &b.0.image)
        .chain(batch.iter().map(|b| &b.0.warped))
        .collect();
    let (semi, desc) = m.forward(data::stack(&maps, device));
    let labels: Vec<Vec<u32>> = batch.iter().map(|b| b.1.clone()).collect();
    let wlabels: Vec<Vec<u32>> = batch.iter().map(|b| b.2.clone()).collect();
    let lp = detector_loss(semi.clone().narrow(0, 0, k), &labels);
    let lwp = detector_loss(semi.narrow(0, k, k), &wlabels);
    let pairs: Vec<_> = batch.iter().map(|b| b.0.pairs.clone()).collect();
    let ld = descriptor_loss(
        desc.clone().narrow(0, 0, k),
        desc.clone().narrow(0, k, k),
        &pairs,
        dparams,
    );
    let ldh = hard.map(|(_, hp)| {
        hardest_negative_loss(
            desc.clone().narrow(0, 0, k),
            desc.narrow(0, k, k),
            &pairs,
            hp,
        )
    });
    let terms = LossTerms {
        lp: scalar(&lp),
        lwp: scalar(&lwp),
        ld: scalar(&ld),
        ldh: ldh.as_ref().map_or(0.0, scalar),
        total: 0.0,
    };
    let ld = match (ldh, hard) {
        (Some(h), Some((w, _))) => ld + h.mul_scalar(*w),
        _ => ld,
    };
    let total = lp + lwp + ld.mul_scalar(lambda);
    let terms = LossTerms {
        total: scalar(&total),
        ..terms
    };
    (total, terms)
}

fn hms(s: f64) -> String {
    if !s.is_finite() {
        return "?".into();
    }
    let s = s as u64;
    format!("{}h{:02}m{:02}s", s / 3600, s / 60 % 60, s % 60)
}
