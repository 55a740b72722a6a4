//! The camera of an ORB-SLAM3 settings file (the `.yaml` passed to its examples), in the
//! settings layout 1.0 (`Camera1.fx`, ...) or the older one (`Camera.fx`, ...).

use std::collections::BTreeMap;
use std::path::Path;

use dkslam_geom::{Distortion, GeomError, PinholeCamera};

use super::read_text;
use crate::{DataError, Result};

/// Reads the camera of an ORB-SLAM3 settings file (the `.yaml` passed to its examples).
///
/// # Errors
/// [`DataError::Read`] when the file cannot be read, and those of [`parse_orbslam3_settings`].
pub fn read_orbslam3_settings(path: &Path) -> Result<PinholeCamera> {
    let text = read_text(path)?;
    parse_orbslam3_settings(&text, path)
}

/// Parses the camera of an ORB-SLAM3 settings file: `Camera.type: "PinHole"`, the
/// intrinsics `fx fy cx cy`, the radial-tangential distortion `k1 k2 p1 p2 [k3]` (zero when
/// absent) and `Camera.width` / `Camera.height`. Both layouts are read: the settings
/// version 1.0 (`Camera1.fx`, ...) and the older one (`Camera.fx`, ...). Only top-level
/// `Camera.*` / `Camera1.*` lines are used; everything else (extractor, viewer, IMU,
/// matrices) is ignored. `path` is only used in error messages.
///
/// # Errors
/// [`DataError::Parse`] naming the file, line and key for a missing key, a value that is
/// not a number or not a valid image size, a camera type other than `PinHole` (the
/// fisheye `KannalaBrandt8` model is not supported), or intrinsics the camera refuses.
pub fn parse_orbslam3_settings(text: &str, path: &Path) -> Result<PinholeCamera> {
    let mut keys: BTreeMap<&str, (usize, &str)> = BTreeMap::new();
    for (i, raw) in text.lines().enumerate() {
        if raw.starts_with(char::is_whitespace) {
            continue;
        }
        let line = raw.split('#').next().unwrap_or("").trim();
        let Some((k, v)) = line.split_once(':') else {
            continue;
        };
        let k = k.trim();
        if k.starts_with("Camera.") || k.starts_with("Camera1.") {
            let v = v.trim().trim_matches('"').trim_matches('\'');
            keys.insert(k, (i + 1, v));
        }
    }
    if keys.is_empty() {
        return Err(DataError::parse(
            path,
            0,
            "no 'Camera.*' or 'Camera1.*' settings; is this an ORB-SLAM3 settings file?",
        ));
    }
    if let Some(&(line, t)) = keys.get("Camera.type") {
        if t != "PinHole" {
            return Err(DataError::parse(
                path,
                line,
                format!("'Camera.type' is '{t}'; only \"PinHole\" is supported"),
            ));
        }
    }
    let find = |name: &str| {
        keys.get(format!("Camera1.{name}").as_str())
            .or_else(|| keys.get(format!("Camera.{name}").as_str()))
            .copied()
    };
    let number = |name: &str, default: Option<f64>| -> Result<(usize, f64)> {
        match find(name) {
            Some((line, v)) => v
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .map(|x| (line, x))
                .ok_or_else(|| {
                    DataError::parse(path, line, format!("'{name}' is '{v}'; expected a number"))
                }),
            None => default.map(|d| (0, d)).ok_or_else(|| {
                DataError::parse(
                    path,
                    0,
                    format!("no 'Camera1.{name}' (settings 1.0) or 'Camera.{name}'"),
                )
            }),
        }
    };
    let (fx_line, fx) = number("fx", None)?;
    let (_, fy) = number("fy", None)?;
    let (_, cx) = number("cx", None)?;
    let (_, cy) = number("cy", None)?;
    let mut size = [0u32; 2];
    for (slot, name) in size.iter_mut().zip(["width", "height"]) {
        let (line, v) = number(name, None)?;
        if !(v.fract() == 0.0 && v >= 1.0 && v <= f64::from(u32::MAX)) {
            return Err(DataError::parse(
                path,
                line,
                format!("'{name}' is {v}; expected a positive whole number of pixels"),
            ));
        }
        // Checked just above: an integer in 1..=u32::MAX.
        *slot = v as u32;
    }
    let mut coefficients = [0.0; 5];
    for (c, name) in coefficients.iter_mut().zip(["k1", "k2", "p1", "p2", "k3"]) {
        *c = number(name, Some(0.0))?.1;
    }
    let [k1, k2, p1, p2, k3] = coefficients;
    let distortion = if coefficients.iter().all(|&c| c == 0.0) {
        Distortion::None
    } else {
        Distortion::RadTan { k1, k2, p1, p2, k3 }
    };
    PinholeCamera::new(fx, fy, cx, cy, size[0], size[1], distortion).map_err(|e| match e {
        GeomError::InvalidCamera(m) => DataError::parse(path, fx_line, m),
        other => DataError::Geom(other),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EUROC_V1: &str = r#"%YAML:1.0
File.version: "1.0"
Camera.type: "PinHole"
# Camera calibration and distortion parameters (OpenCV)
Camera1.fx: 458.654
Camera1.fy: 457.296
Camera1.cx: 367.215
Camera1.cy: 248.375
Camera1.k1: -0.28340811
Camera1.k2: 0.07395907
Camera1.p1: 0.00019359
Camera1.p2: 1.76187114e-05
Camera.width: 752
Camera.height: 480
Camera.fps: 20
Camera.RGB: 1
Tbc: !!opencv-matrix
   rows: 4
   cols: 4
   dt: f
   data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
ORBextractor.nFeatures: 1000
"#;

    const KITTI_OLD: &str = "%YAML:1.0\nCamera.type: \"PinHole\"\nCamera.fx: 718.856\nCamera.fy: 718.856\nCamera.cx: 607.1928\nCamera.cy: 185.2157\nCamera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\nCamera.width: 1241\nCamera.height: 376\nCamera.fps: 10.0\n";

    #[test]
    fn both_settings_layouts_are_read() {
        let p = Path::new("euroc.yaml");
        let c = parse_orbslam3_settings(EUROC_V1, p).expect("v1.0");
        assert_eq!((c.width, c.height), (752, 480));
        assert_eq!(
            (c.fx, c.fy, c.cx, c.cy),
            (458.654, 457.296, 367.215, 248.375)
        );
        assert_eq!(
            c.distortion.coefficients(),
            [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]
        );
        let c = parse_orbslam3_settings(KITTI_OLD, Path::new("kitti.yaml")).expect("old layout");
        assert_eq!((c.width, c.height), (1241, 376));
        assert_eq!(c.fx, 718.856);
        assert_eq!(c.distortion, Distortion::None);
    }

    #[test]
    fn errors_name_the_file_line_and_key() {
        let p = Path::new("settings.yaml");
        let err = |text: &str| {
            parse_orbslam3_settings(text, p)
                .expect_err("refused")
                .to_string()
        };
        let e = err(&EUROC_V1.replace("Camera1.cy: 248.375\n", ""));
        assert!(
            e.contains("settings.yaml") && e.contains("Camera1.cy"),
            "{e}"
        );
        let e = err(&EUROC_V1.replace("Camera1.fy: 457.296", "Camera1.fy: fast"));
        assert!(
            e.contains("settings.yaml:6") && e.contains("'fy' is 'fast'"),
            "{e}"
        );
        let e = err(&EUROC_V1.replace("\"PinHole\"", "\"KannalaBrandt8\""));
        assert!(e.contains(":3:") && e.contains("KannalaBrandt8"), "{e}");
        let e = err(&EUROC_V1.replace("Camera.width: 752", "Camera.width: 75.2"));
        assert!(e.contains("'width' is 75.2"), "{e}");
        let e = err("ORBextractor.nFeatures: 1000\n");
        assert!(e.contains("no 'Camera.*'"), "{e}");
        let e = err(&EUROC_V1.replace("Camera1.fx: 458.654", "Camera1.fx: -458.654"));
        assert!(e.contains("settings.yaml:5"), "{e}");
    }
}
