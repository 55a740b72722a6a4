//! `cargo xtask eval --check`: runs the cases of `docs/baselines.toml` (the engine of
//! `dkslam run`, in-process; once, or once per seed and start frame of the case's `seeds`
//! and `starts`) and fails when one regresses beyond its stated tolerance.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Deserialize;

/// The baseline file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Baselines {
    version: u32,
    case: Vec<Case>,
}

/// One case: what to run, what it measured, how far it may fall.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Case {
    name: String,
    /// A synthetic preset (rendered on the fly) ...
    synthetic: Option<String>,
    /// ... or `[kind, path]` of a dataset, the path relative to the workspace root.
    dataset: Option<[String; 2]>,
    frames: Option<usize>,
    #[serde(default)]
    no_loop: bool,
    /// Async mode (`dkslam run --async`).
    #[serde(default, rename = "async")]
    async_mode: bool,
    /// Async mode with the local BA on a mapping thread (`dkslam run --local-ba-thread`).
    #[serde(default)]
    local_ba_thread: bool,
    /// The learned extractor with the embedded model (`dkslam run --learned`).
    #[serde(default)]
    learned: bool,
    /// Run the case once per `tracker.seed` in this list (the seed draws the RANSAC samples,
    /// and with them the initial map) and, with `starts`, from each start frame: then the
    /// check is on the median ATE, the mean tracked fraction, the median number of loops and
    /// the median frame rate over the runs. One monocular run is chaotic (one different match
    /// moves where it ends); several say whether a change regressed. Without either, one run
    /// with the default configuration from frame 0.
    #[serde(default)]
    seeds: Vec<u64>,
    /// Start frames (`dkslam run --start`), each run with every seed of `seeds` (or the
    /// default configuration); without it, frame 0.
    #[serde(default)]
    starts: Vec<usize>,
    /// Measured: ATE after Sim(3) alignment, metres.
    ate_sim3_m: f64,
    /// Measured: fraction of frames tracked.
    tracked: f64,
    /// Measured: loops closed.
    loops: usize,
    /// Measured (release build): frames per second.
    frames_per_s: f64,
    /// Fails when ATE > ate_sim3_m * (1 + ate_rel_tolerance) + ate_abs_tolerance_m.
    ate_rel_tolerance: f64,
    ate_abs_tolerance_m: f64,
    /// Fails when the tracked fraction < tracked - tracked_tolerance.
    tracked_tolerance: f64,
    /// Release builds only: fails below this fraction of frames_per_s.
    speed_fraction: f64,
}

/// What one case measured (one run, or the summary over its runs).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Measured {
    /// ATE after Sim(3) alignment, metres (NaN: no ATE).
    ate: f64,
    /// Fraction of frames tracked.
    tracked: f64,
    loops: usize,
    frames_per_s: f64,
}

impl Measured {
    /// Over several runs: the median ATE (a run without one counts as the worst), the mean
    /// tracked fraction, the median number of loops (the lower middle one of an even count)
    /// and the median frame rate.
    fn over(runs: &[Measured]) -> Measured {
        use crate::coarse_eval::median;
        let ate = median(
            &mut runs
                .iter()
                .map(|r| if r.ate.is_nan() { f64::INFINITY } else { r.ate })
                .collect::<Vec<_>>(),
        );
        let mut loops: Vec<usize> = runs.iter().map(|r| r.loops).collect();
        loops.sort_unstable();
        Measured {
            ate: if ate.is_finite() { ate } else { f64::NAN },
            tracked: runs.iter().map(|r| r.tracked).sum::<f64>() / runs.len().max(1) as f64,
            loops: loops
                .get(loops.len().saturating_sub(1) / 2)
                .copied()
                .unwrap_or(0),
            frames_per_s: median(&mut runs.iter().map(|r| r.frames_per_s).collect::<Vec<_>>()),
        }
    }
}

fn number(json: &serde_json::Value, key: &str) -> Result<f64> {
    crate::kitti_eval::number(json, key)
        .with_context(|| format!("the run's summary has no number `{key}`"))
}

/// Reads and checks the baseline file.
fn read(path: &Path) -> Result<Baselines> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the baselines {}", path.display()))?;
    let b: Baselines = toml::from_str(&text)
        .with_context(|| format!("{}: not a baseline file", path.display()))?;
    if b.version != 1 {
        bail!(
            "{}: version {} (this build reads version 1)",
            path.display(),
            b.version
        );
    }
    for c in &b.case {
        if c.synthetic.is_some() == c.dataset.is_some() {
            bail!(
                "{}: case `{}` needs exactly one of `synthetic` and `dataset`",
                path.display(),
                c.name
            );
        }
        for (field, v) in [
            ("ate_rel_tolerance", c.ate_rel_tolerance),
            ("ate_abs_tolerance_m", c.ate_abs_tolerance_m),
            ("tracked_tolerance", c.tracked_tolerance),
            ("speed_fraction", c.speed_fraction),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                bail!(
                    "{}: case `{}`: `{field}` must be a non-negative number, got {v}",
                    path.display(),
                    c.name
                );
            }
        }
    }
    Ok(b)
}

/// Runs every case (or those whose name contains `only`) and compares.
pub fn check(root: &Path, file: &Path, only: Option<&str>, out: &Path) -> Result<()> {
    let b = read(file)?;
    let release = !cfg!(debug_assertions);
    let selected = |c: &&Case| only.is_none_or(|o| c.name.contains(o));
    if b.case.iter().filter(selected).any(|c| c.learned) {
        // The learned extractor loads ONNX Runtime from the environment variable.
        let lib = crate::ort_setup::ensure_onnxruntime(root)?;
        std::env::set_var("ORT_DYLIB_PATH", &lib);
    }
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for c in b.case.iter().filter(selected) {
        let dataset = match &c.dataset {
            Some([kind, path]) => {
                let p: PathBuf = root.join(path);
                if !p.exists() {
                    bail!(
                        "case `{}`: dataset folder {} does not exist ({} of {})",
                        c.name,
                        p.display(),
                        path,
                        file.display()
                    );
                }
                Some(vec![kind.clone(), p.display().to_string()])
            }
            None => None,
        };
        println!("== {}", c.name);
        let run = |config: Option<PathBuf>, start: usize, out: PathBuf| -> Result<Measured> {
            let summary = dkslam_cli::runner::run(&dkslam_cli::runner::RunOptions {
                dataset: dataset.clone(),
                synthetic: c.synthetic.clone().unwrap_or_else(|| "room-orbit".into()),
                out,
                frames: c.frames,
                start,
                no_loop: c.no_loop,
                async_mode: c.async_mode,
                local_ba_thread: c.local_ba_thread,
                learned: c.learned,
                config,
                ..Default::default()
            })
            .with_context(|| format!("running case `{}` from frame {start}", c.name))?;
            let s = &summary.json;
            let frames = number(s, "frames")?;
            Ok(Measured {
                tracked: number(s, "tracked")? / frames.max(1.0),
                ate: number(s, "ate_sim3_m")?,
                loops: number(s, "loops")? as usize,
                frames_per_s: number(s, "frames_per_s")?,
            })
        };
        let case_out = out.join(&c.name);
        let (m, runs_note) = if c.seeds.is_empty() && c.starts.is_empty() {
            (run(None, 0, case_out)?, String::new())
        } else {
            // One configuration per seed (`None`: the defaults), each run from every start.
            let mut configs: Vec<(String, Option<PathBuf>)> = crate::coarse_eval::seed_configs(
                &dkslam::SlamConfig::default(),
                &c.seeds,
                &case_out,
            )?
            .into_iter()
            .map(|(seed, path)| (format!("s{seed}"), Some(path)))
            .collect();
            if configs.is_empty() {
                configs.push(("default".into(), None));
            }
            let starts = if c.starts.is_empty() {
                vec![0]
            } else {
                c.starts.clone()
            };
            let mut runs = Vec::new();
            let mut listed = Vec::new();
            for &start in &starts {
                for (label, config) in &configs {
                    println!("-- from frame {start}, {label}");
                    let dir = case_out.join(format!("start-{start:02}-{label}"));
                    let r = run(config.clone(), start, dir)?;
                    listed.push(format!("{start}/{label} {:.3}", r.ate));
                    runs.push(r);
                }
            }
            let note = format!(
                " (median of {} runs, start/seed ATE: {})",
                runs.len(),
                listed.join(", ")
            );
            (Measured::over(&runs), note)
        };
        let Measured {
            tracked,
            ate,
            loops,
            frames_per_s: fps,
        } = m;
        let mut bad = Vec::new();
        let ate_limit = c.ate_sim3_m * (1.0 + c.ate_rel_tolerance) + c.ate_abs_tolerance_m;
        if ate.is_nan() || ate > ate_limit {
            bad.push(format!("ATE {ate:.3} m > {ate_limit:.3} m"));
        }
        let tracked_limit = c.tracked - c.tracked_tolerance;
        if tracked < tracked_limit {
            bad.push(format!("tracked {tracked:.3} < {tracked_limit:.3}"));
        }
        if loops < c.loops {
            bad.push(format!("{loops} loops < {}", c.loops));
        }
        let fps_limit = c.frames_per_s * c.speed_fraction;
        let speed = if release {
            if fps < fps_limit {
                bad.push(format!("{fps:.1} frames/s < {fps_limit:.1}"));
            }
            format!("{fps:.1} (>= {fps_limit:.1})")
        } else {
            format!("{fps:.1} (not checked: debug build)")
        };
        rows.push(format!(
            "| {}{runs_note} | {ate:.3} (<= {ate_limit:.3}) | {tracked:.3} (>= {tracked_limit:.3}) | {loops} (>= {}) | {speed} | {} |",
            c.name,
            c.loops,
            if bad.is_empty() { "ok".to_string() } else { bad.join("; ") }
        ));
        if !bad.is_empty() {
            failures.push(format!("{}: {}", c.name, bad.join("; ")));
        }
    }
    if rows.is_empty() {
        bail!("no case of {} matches {:?}", file.display(), only);
    }
    let table = format!(
        "Baseline check against {} ({} build)\n\n| case | ATE Sim(3) m | tracked | loops | frames/s | result |\n|---|---|---|---|---|---|\n{}\n",
        file.display(),
        if release { "release" } else { "debug" },
        rows.join("\n")
    );
    crate::eval::write_report(out, &table)?;
    println!("\n{table}");
    if !failures.is_empty() {
        bail!(
            "{} case(s) regressed: {}",
            failures.len(),
            failures.join(" | ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checked_in_baselines_parse() {
        let root = crate::workspace_root();
        let b = read(&root.join("docs/baselines.toml")).expect("docs/baselines.toml");
        assert!(!b.case.is_empty());
    }

    #[test]
    fn a_case_over_seeds_checks_the_medians_and_counts_a_missing_ate_as_the_worst() {
        let m = |ate: f64, tracked: f64, loops: usize, fps: f64| Measured {
            ate,
            tracked,
            loops,
            frames_per_s: fps,
        };
        let runs = [
            m(0.05, 1.0, 1, 30.0),
            m(f64::NAN, 0.5, 0, 10.0),
            m(0.02, 0.9, 1, 20.0),
        ];
        let o = Measured::over(&runs);
        assert_eq!(o.ate, 0.05, "NaN sorts above 0.05");
        assert!((o.tracked - 0.8).abs() < 1e-12);
        assert_eq!((o.loops, o.frames_per_s), (1, 20.0));
        // Even counts: the mean of the middle two, and the lower middle loop count.
        let o = Measured::over(&runs[..2]);
        assert!(
            o.ate.is_nan(),
            "the middle of (0.05, none) is no ATE: {}",
            o.ate
        );
        assert_eq!((o.loops, o.frames_per_s), (0, 20.0));
        let o = Measured::over(&[runs[0], runs[2]]);
        assert!((o.ate - 0.035).abs() < 1e-12);
    }

    #[test]
    fn bad_baseline_files_name_the_problem() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("b.toml");
        std::fs::write(&p, "version = 1\n[[case]]\nname = \"x\"\nframes = 3\n").expect("write");
        let e = format!("{:#}", read(&p).expect_err("missing fields"));
        assert!(e.contains("b.toml") && e.contains("ate_sim3_m"), "{e}");
        std::fs::write(
            &p,
            "version = 1\n[[case]]\nname = \"x\"\nate_sim3_m = 0.1\ntracked = 1.0\nloops = 0\nframes_per_s = 1.0\nate_rel_tolerance = 0.5\nate_abs_tolerance_m = 0.0\ntracked_tolerance = 0.1\nspeed_fraction = 0.5\n",
        )
        .expect("write");
        let e = format!("{:#}", read(&p).expect_err("no source"));
        assert!(e.contains("exactly one of"), "{e}");
        std::fs::write(&p, "version = 2\ncase = []\n").expect("write");
        let e = format!("{:#}", read(&p).expect_err("version"));
        assert!(e.contains("version 2"), "{e}");
    }
}
