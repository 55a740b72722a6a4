//! Finding and loading the ONNX Runtime shared library (ort's `load-dynamic`).
//!
//! Search order:
//! 1. `ORT_DYLIB_PATH` (must name an existing file);
//! 2. beside the running executable: the library itself, or an `onnxruntime/` folder as
//!    [`install`] writes it (so that an installed `dkslam` can ship with its runtime);
//! 3. a copy provisioned under a cargo target folder, `target/onnxruntime/` (made by
//!    `cargo xtask` on first use with `python3 -m pip install --no-deps --target
//!    target/onnxruntime onnxruntime==1.32.0`), looked for in `CARGO_TARGET_DIR` and in the
//!    `target` folders above the running executable and the current directory;
//! 4. the per-user cache, [`user_cache_dir`] (`$XDG_CACHE_HOME/dkslam/onnxruntime`, else
//!    `~/.cache/dkslam/onnxruntime`; `%LOCALAPPDATA%\dkslam\onnxruntime` on Windows), where
//!    `dkslam setup-ort` installs it, so that a `dkslam` installed with `cargo install` works
//!    from any folder;
//! 5. the `onnxruntime` package of the `python3` on `PATH`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::{FeatureError, Result};

/// The ONNX Runtime version the project provisions.
pub const ORT_VERSION: &str = "1.32.0";
/// Folder (under a cargo target folder) that `cargo xtask` installs ONNX Runtime into.
pub const PROVISIONED_DIR: &str = "onnxruntime";

/// What to run when the library is missing.
pub fn install_hint() -> String {
    format!(
        "run `dkslam setup-ort` (installs it into the per-user cache) or, in a checkout, `cargo xtask setup-ort` \
         (both run `python3 -m pip install --no-deps --target DIR onnxruntime=={ORT_VERSION}`), \
         or set ORT_DYLIB_PATH to a libonnxruntime.so of version >= 1.22"
    )
}

/// The per-user folder that `dkslam setup-ort` installs ONNX Runtime into:
/// `$XDG_CACHE_HOME/dkslam/onnxruntime`, else `$HOME/.cache/dkslam/onnxruntime` (on Windows
/// `%LOCALAPPDATA%\dkslam\onnxruntime`); `None` when none of these variables is set.
pub fn user_cache_dir() -> Option<PathBuf> {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let base = if cfg!(windows) {
        var("LOCALAPPDATA")
    } else {
        var("XDG_CACHE_HOME").or_else(|| var("HOME").map(|h| h.join(".cache")))
    };
    base.map(|b| b.join("dkslam").join(PROVISIONED_DIR))
}

/// Installs ONNX Runtime [`ORT_VERSION`] from PyPI into `dest` (`python3 -m pip install
/// --no-deps --upgrade --target DEST onnxruntime==VERSION`) and returns the library's path.
///
/// # Errors
/// [`FeatureError::Runtime`] when python3 or pip cannot run, pip fails, or the library is not
/// where the wheel puts it.
pub fn install(dest: &Path) -> Result<PathBuf> {
    let status = std::process::Command::new("python3")
        .args(["-m", "pip", "install", "--quiet", "--no-deps", "--upgrade", "--target"])
        .arg(dest)
        .arg(format!("onnxruntime=={ORT_VERSION}"))
        .status()
        .map_err(|e| {
            FeatureError::Runtime(format!(
                "cannot run python3 -m pip ({e}): python3 with pip is needed to fetch ONNX Runtime from PyPI"
            ))
        })?;
    if !status.success() {
        return Err(FeatureError::Runtime(format!(
            "pip could not install onnxruntime=={ORT_VERSION} into {} ({status})",
            dest.display()
        )));
    }
    lib_in_package(&dest.join("onnxruntime")).ok_or_else(|| {
        FeatureError::Runtime(format!(
            "pip finished but {} holds no ONNX Runtime library",
            dest.join("onnxruntime/capi").display()
        ))
    })
}

/// The shared library inside an `onnxruntime` Python package folder (`.../onnxruntime`).
fn lib_in_package(pkg: &Path) -> Option<PathBuf> {
    lib_in(&pkg.join("capi"))
}

/// The ONNX Runtime library file directly in `dir` (`libonnxruntime.so*`,
/// `libonnxruntime.*.dylib` or `onnxruntime.dll`), preferring the fully versioned name (the
/// wheel ships no unversioned one).
fn lib_in(dir: &Path) -> Option<PathBuf> {
    let mut libs: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.file_name().and_then(|n| n.to_str()).is_some_and(|n| {
                    n.starts_with("libonnxruntime.so")
                        || n.starts_with("libonnxruntime.") && n.ends_with(".dylib")
                        || n == "onnxruntime.dll"
                })
        })
        .collect();
    libs.sort();
    libs.into_iter().max_by_key(|p| p.as_os_str().len())
}

fn provisioned_in(target: &Path) -> Option<PathBuf> {
    lib_in_package(&target.join(PROVISIONED_DIR).join("onnxruntime"))
}

/// The library beside the running executable: as a file there, or in an `onnxruntime/`
/// folder written by [`install`].
fn beside_executable() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?;
    lib_in(dir).or_else(|| provisioned_in(dir))
}

fn target_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(t) = std::env::var_os("CARGO_TARGET_DIR") {
        dirs.push(PathBuf::from(t));
    }
    let mut starts = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        starts.push(exe);
    }
    if let Ok(cwd) = std::env::current_dir() {
        starts.push(cwd);
    }
    for s in starts {
        for a in s.ancestors() {
            if a.file_name().is_some_and(|n| n == "target") {
                dirs.push(a.to_path_buf());
            }
            let t = a.join("target");
            if t.is_dir() {
                dirs.push(t);
            }
        }
    }
    dirs
}

fn from_python() -> Option<PathBuf> {
    let out = std::process::Command::new("python3")
        .args([
            "-c",
            "import onnxruntime, os; print(os.path.dirname(onnxruntime.__file__))",
        ])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let dir = String::from_utf8(out.stdout).ok()?;
    lib_in_package(Path::new(dir.trim()))
}

/// Finds the ONNX Runtime library.
///
/// # Errors
/// [`FeatureError::Runtime`] saying where it looked and what to run.
pub fn find_onnxruntime() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        return Err(FeatureError::Runtime(format!(
            "ORT_DYLIB_PATH={} does not name a file; {}",
            p.display(),
            install_hint()
        )));
    }
    if let Some(p) = beside_executable() {
        return Ok(p);
    }
    let dirs = target_dirs();
    for d in &dirs {
        if let Some(p) = provisioned_in(d) {
            return Ok(p);
        }
    }
    let cache = user_cache_dir();
    if let Some(p) = cache
        .as_ref()
        .and_then(|c| lib_in_package(&c.join("onnxruntime")))
    {
        return Ok(p);
    }
    if let Some(p) = from_python() {
        return Ok(p);
    }
    Err(FeatureError::Runtime(format!(
        "libonnxruntime not found (looked at ORT_DYLIB_PATH, beside the executable, {} under {}, the per-user cache {}, and python3's onnxruntime package); {}",
        PROVISIONED_DIR,
        if dirs.is_empty() { "no target folder".to_string() } else { dirs.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ") },
        cache.map_or_else(|| "(no HOME or XDG_CACHE_HOME)".to_string(), |c| c.display().to_string()),
        install_hint()
    )))
}

static ENVIRONMENT: OnceLock<std::result::Result<ort::environment::Environment, String>> =
    OnceLock::new();

/// The process-wide ONNX Runtime environment, loading the library on first use.
///
/// # Errors
/// [`FeatureError::Runtime`] when the library cannot be found or loaded.
pub fn environment() -> Result<&'static ort::environment::Environment> {
    let env = ENVIRONMENT.get_or_init(|| {
        let path = find_onnxruntime().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path)
            .map_err(|e| format!("cannot load {}: {e}; {}", path.display(), install_hint()))?;
        builder.with_name("dkslam").build().map_err(|e| {
            format!(
                "cannot create the ONNX Runtime environment from {}: {e}",
                path.display()
            )
        })
    });
    env.as_ref().map_err(|e| FeatureError::Runtime(e.clone()))
}
