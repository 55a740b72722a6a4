//! `cargo xtask eval --check`: runs the cases of `docs/baselines.toml` (the engine of
//! `dkslam run`, in-process, synchronous mode) and fails when one regresses beyond its stated
//! tolerance.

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
        let summary = dkslam_cli::runner::run(&dkslam_cli::runner::RunOptions {
            dataset,
            synthetic: c.synthetic.clone().unwrap_or_else(|| "room-orbit".into()),
            out: out.join(&c.name),
            frames: c.frames,
            no_loop: c.no_loop,
            async_mode: c.async_mode,
            local_ba_thread: c.local_ba_thread,
            learned: c.learned,
            ..Default::default()
        })
        .with_context(|| format!("running case `{}`", c.name))?;
        let s = &summary.json;
        let frames = number(s, "frames")?;
        let tracked = number(s, "tracked")? / frames.max(1.0);
        let ate = number(s, "ate_sim3_m")?;
        let loops = number(s, "loops")? as usize;
        let fps = number(s, "frames_per_s")?;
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
            "| {} | {ate:.3} (<= {ate_limit:.3}) | {tracked:.3} (>= {tracked_limit:.3}) | {loops} (>= {}) | {speed} | {} |",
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
