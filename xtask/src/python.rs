//! `cargo xtask wheel` and `cargo xtask pytest` (issue 27): the `dkslam` Python wheel
//! (`crates/dkslam-py`, PyO3 abi3) built with maturin from PyPI, and its pytest suite run in
//! a fresh virtual environment into which only the wheel, numpy, pytest and matplotlib are
//! installed.
//!
//! Everything goes under the target folder: `py-tools/` (a virtual environment holding
//! maturin, made once), `wheels/` (the wheels), `py-test/` (the test environment, made anew
//! on every `pytest`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

/// maturin's version range (PyPI).
const MATURIN: &str = "maturin>=1.7,<2";

fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from)
}

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

fn run(cmd: &mut Command, what: &str) -> Result<()> {
    let status = cmd.status().with_context(|| format!("starting {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    Ok(())
}

/// A virtual environment at `dir` (made when missing) and its interpreter.
fn venv(dir: &Path) -> Result<PathBuf> {
    let py = dir.join("bin").join("python");
    if !py.is_file() {
        run(
            Command::new(python()).args(["-m", "venv"]).arg(dir),
            &format!("{} -m venv {}", python(), dir.display()),
        )?;
    }
    Ok(py)
}

fn pip_install(py: &Path, args: &[&str]) -> Result<()> {
    run(
        Command::new(py)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args(args),
        &format!("pip install {}", args.join(" ")),
    )
}

/// Builds the wheel with maturin (`release` or the dev profile, whose tracking crates run at
/// opt-level 3 too) and returns its path.
pub fn wheel(root: &Path, release: bool) -> Result<PathBuf> {
    let target = target_dir(root);
    let tools = target.join("py-tools");
    let py = venv(&tools)?;
    let maturin = tools.join("bin").join("maturin");
    if !maturin.is_file() {
        eprintln!("installing {MATURIN} into {} (pip, once)", tools.display());
        pip_install(&py, &[MATURIN])?;
    }
    let out = target.join("wheels");
    // Old wheels out first, so that the one installed is the one just built.
    if out.is_dir() {
        for e in std::fs::read_dir(&out)? {
            let p = e?.path();
            if p.extension().is_some_and(|x| x == "whl") {
                std::fs::remove_file(&p)?;
            }
        }
    }
    let mut cmd = Command::new(&maturin);
    cmd.current_dir(root)
        .args(["build", "--manifest-path", "crates/dkslam-py/Cargo.toml"])
        .arg("--out")
        .arg(&out)
        .args(["--interpreter", &python()]);
    if release {
        cmd.arg("--release");
    } else {
        cmd.args(["--profile", "dev"]);
    }
    run(&mut cmd, "maturin build")?;
    let wheel = std::fs::read_dir(&out)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "whl"))
        .with_context(|| format!("maturin wrote no wheel into {}", out.display()))?;
    eprintln!("wheel: {}", wheel.display());
    Ok(wheel)
}

/// Builds the wheel and the `dkslam` binary (the same profile), makes a fresh virtual
/// environment, installs the wheel with numpy and pytest, and runs the pytest suite
/// (`crates/dkslam-py/tests`; `args` go to pytest).
pub fn pytest(root: &Path, release: bool, args: &[String]) -> Result<()> {
    let wheel = wheel(root, release)?;
    // The CLI whose trajectory the bindings must reproduce byte for byte.
    let mut build = crate::cargo();
    build
        .current_dir(root)
        .args(["build", "-p", "dkslam-cli", "--bin", "dkslam"]);
    if release {
        build.arg("--release");
    }
    run(&mut build, "cargo build -p dkslam-cli")?;
    let target = target_dir(root);
    let cli = target
        .join(if release { "release" } else { "debug" })
        .join("dkslam");
    let env_dir = target.join("py-test");
    if env_dir.exists() {
        std::fs::remove_dir_all(&env_dir)
            .with_context(|| format!("removing the old {}", env_dir.display()))?;
    }
    let py = venv(&env_dir)?;
    let wheel_arg = wheel.display().to_string();
    // matplotlib for examples/python/run_kitti.py, which a test runs.
    pip_install(&py, &[&wheel_arg, "numpy", "pytest", "matplotlib"])?;
    let lib = crate::ort_setup::ensure_onnxruntime(root)?;
    run(
        Command::new(&py)
            .current_dir(root)
            .args(["-m", "pytest", "-q", "crates/dkslam-py/tests"])
            .args(args)
            .env("DKSLAM_CLI", &cli)
            .env("DKSLAM_REPO", root)
            .env("ORT_DYLIB_PATH", &lib),
        "pytest",
    )
}

/// The packages of the quantisation environment (`target/py-quant`): ONNX Runtime at the
/// version dkslam loads, so that the quantiser writes what that runtime runs.
fn quant_packages() -> Vec<String> {
    vec![
        format!("onnxruntime=={}", dkslam_features::runtime::ORT_VERSION),
        "onnx>=1.16,<2".into(),
        "numpy>=1.24".into(),
        "pillow>=10".into(),
    ]
}

/// `cargo xtask quantize` (issue 24): static int8 quantisation of a keypoint model with ONNX
/// Runtime's quantiser (`training/quantize.py`), in a virtual environment under the target
/// folder made on first use. None of these packages is a dependency of dkslam.
pub fn quantize(
    root: &Path,
    model: &Path,
    out: &Path,
    images: &Path,
    extra: &[String],
) -> Result<()> {
    if !model.is_file() {
        bail!("{}: no such model file", model.display());
    }
    if !images.is_dir() {
        bail!(
            "{}: no such folder of calibration images (--images DIR)",
            images.display()
        );
    }
    let env_dir = target_dir(root).join("py-quant");
    let py = venv(&env_dir)?;
    let ready = Command::new(&py)
        .args(["-c", "import onnxruntime, onnx, numpy, PIL"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ready {
        let pkgs = quant_packages();
        eprintln!(
            "installing {} into {} (pip, once)",
            pkgs.join(" "),
            env_dir.display()
        );
        let args: Vec<&str> = pkgs.iter().map(String::as_str).collect();
        pip_install(&py, &args)?;
    }
    run(
        Command::new(&py)
            .arg(root.join("training").join("quantize.py"))
            .arg("--model")
            .arg(model)
            .arg("--out")
            .arg(out)
            .arg("--images")
            .arg(images)
            .args(extra),
        "training/quantize.py",
    )
}
