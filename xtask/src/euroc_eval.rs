//! `cargo xtask eval euroc`: runs `dkslam run` (release build) on each sequence of a EuRoC MAV
//! root (`<root>/MH_01_easy/mav0`, ... or `root` itself when it holds `mav0/`) and prints ATE
//! (Sim(3), against `mav0/state_groundtruth_estimate0/data.csv` converted to the camera) per
//! sequence and on average, with frames tracked, loops and frames/s. `--ablation` adds the
//! coarse stage on, loop closing off and the learned extractor.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::kitti_eval::{fmt, number, run_counts, run_variant, variants};

/// The `mav0` folders: of the named sequences, else of every sub-folder that has one, else of
/// `root` itself.
fn sequences(root: &Path, names: &[String]) -> Result<Vec<(String, PathBuf)>> {
    let has_cam = |d: &Path| d.join("mav0/cam0/data.csv").is_file();
    if !names.is_empty() {
        return names
            .iter()
            .map(|n| {
                let d = root.join(n);
                if has_cam(&d) {
                    Ok((n.clone(), d.join("mav0")))
                } else {
                    bail!(
                        "no EuRoC sequence {n} under {} (expected {n}/mav0/cam0/data.csv)",
                        root.display()
                    )
                }
            })
            .collect();
    }
    let mut found: Vec<(String, PathBuf)> = std::fs::read_dir(root)
        .with_context(|| format!("reading {}", root.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| has_cam(&e.path()))
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                e.path().join("mav0"),
            )
        })
        .collect();
    found.sort();
    if found.is_empty() {
        if has_cam(root) {
            let name = root
                .file_name()
                .map_or("sequence".into(), |n| n.to_string_lossy().into_owned());
            found.push((name, root.join("mav0")));
        } else {
            bail!(
                "no EuRoC sequence under {} (expected NAME/mav0/cam0/data.csv or mav0/cam0/data.csv)",
                root.display()
            );
        }
    }
    Ok(found)
}

/// Runs the evaluation.
pub fn run(root: &Path, names: &[String], ablation: bool, out: &Path) -> Result<()> {
    let workspace = crate::workspace_root();
    let seqs = sequences(root, names)?;
    let variants = variants(ablation);
    let mut table = String::from(
        "| sequence | variant | frames | tracked | maps | loops | ATE Sim(3) (m) | frames/s |\n|---|---|---|---|---|---|---|---|\n",
    );
    let mut ates: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    for (label, dir) in &seqs {
        for (vi, v) in variants.iter().enumerate() {
            let (_, s) = run_variant(&workspace, "euroc", (label, dir), out, v)?;
            let ate = number(&s, "ate_sim3_m");
            if let Some(a) = ate {
                ates[vi].push(a);
            }
            table.push_str(&format!(
                "| {label} | {} | {} | {} | {} |\n",
                v.name,
                run_counts(&s),
                fmt(ate, 3),
                fmt(number(&s, "frames_per_s"), 1),
            ));
        }
    }
    for (v, a) in variants.iter().zip(&ates) {
        if !a.is_empty() {
            table.push_str(&format!(
                "| average ({} sequences with an ATE) | {} | | | | | {:.3} | |\n",
                a.len(),
                v.name,
                a.iter().sum::<f64>() / a.len() as f64
            ));
        }
    }
    println!("{table}");
    let report = crate::eval::write_report(out, &table)?;
    eprintln!("wrote {}", report.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sequences_are_found_or_named_in_the_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        for n in ["MH_02_easy", "MH_01_easy"] {
            let cam = dir.path().join(n).join("mav0/cam0");
            std::fs::create_dir_all(&cam).expect("mkdir");
            std::fs::write(cam.join("data.csv"), "#timestamp,filename\n").expect("write");
        }
        std::fs::create_dir_all(dir.path().join("notes")).expect("mkdir");
        let found = sequences(dir.path(), &[]).expect("found");
        let names: Vec<&str> = found.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["MH_01_easy", "MH_02_easy"]);
        assert!(found[0].1.ends_with("MH_01_easy/mav0"));
        let one = sequences(&dir.path().join("MH_02_easy"), &[]).expect("root itself");
        assert_eq!(one.len(), 1);
        let e = sequences(dir.path(), &["V1_01_easy".into()])
            .expect_err("missing")
            .to_string();
        assert!(e.contains("V1_01_easy/mav0/cam0/data.csv"), "{e}");
        let e = sequences(&dir.path().join("notes"), &[])
            .expect_err("empty")
            .to_string();
        assert!(e.contains("no EuRoC sequence"), "{e}");
    }
}
