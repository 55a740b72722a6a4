//! The KITTI odometry `calib.txt`: the `P0:` row of the left grayscale camera.

use std::path::Path;

use dkslam_geom::{Distortion, GeomError, PinholeCamera};

use super::{parse_finite, read_text};
use crate::{DataError, Result};

/// Tolerance on the fixed entries of a KITTI projection matrix (zero skew, third row `0 0 1`).
const KITTI_STRUCTURE_TOLERANCE: f64 = 1e-9;

/// Reads the left grayscale camera (`P0:` row) of a KITTI odometry `calib.txt`. KITTI images
/// are rectified, so there is no distortion; the file does not give the image size.
///
/// # Errors
/// [`DataError::Read`] when the file cannot be read, and those of [`parse_kitti_calib`].
pub fn read_kitti_calib(path: &Path, width: u32, height: u32) -> Result<PinholeCamera> {
    let text = read_text(path)?;
    parse_kitti_calib(&text, path, width, height)
}

/// Parses the text of a KITTI odometry `calib.txt`: the row `P0:` followed by the 12
/// numbers of the 3x4 projection matrix, row-major (`fx = P[0]`, `cx = P[2]`, `fy = P[5]`,
/// `cy = P[6]`). Other rows are ignored. `path` is only used in error messages.
///
/// # Errors
/// [`DataError::Parse`] naming the file and line for a missing or repeated `P0:` row, a
/// wrong number of values, a value that is not a finite number, a non-zero skew, a third
/// row other than `0 0 1`, or intrinsics the camera refuses (non-positive focal lengths);
/// [`DataError::Geom`] with [`GeomError::InvalidCamera`] for an empty image size.
pub fn parse_kitti_calib(
    text: &str,
    path: &Path,
    width: u32,
    height: u32,
) -> Result<PinholeCamera> {
    const KEY: &str = "P0:";
    if width == 0 || height == 0 {
        return Err(DataError::Geom(GeomError::InvalidCamera(format!(
            "image size {width}x{height}: expected width and height > 0"
        ))));
    }
    let mut found: Option<(usize, [f64; 12])> = None;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let Some(rest) = raw.trim().strip_prefix(KEY) else {
            continue;
        };
        if let Some((first, _)) = found {
            return Err(DataError::parse(
                path,
                line_no,
                format!("second '{KEY}' row (the first is on line {first}); expected one"),
            ));
        }
        let fields: Vec<&str> = rest.split_whitespace().collect();
        if fields.len() != 12 {
            return Err(DataError::parse(
                path,
                line_no,
                format!(
                    "'{KEY}' row has {} values; expected 12 (the 3x4 projection matrix, row-major)",
                    fields.len()
                ),
            ));
        }
        let mut p = [0.0; 12];
        for (k, (slot, field)) in p.iter_mut().zip(&fields).enumerate() {
            *slot = parse_finite(field).ok_or_else(|| {
                DataError::parse(
                    path,
                    line_no,
                    format!("'{KEY}' value {}: '{field}' is not a finite number", k + 1),
                )
            })?;
        }
        let expected_zero_or_one = [
            (1, 0.0, "skew P[1]"),
            (4, 0.0, "P[4]"),
            (8, 0.0, "P[8]"),
            (9, 0.0, "P[9]"),
            (10, 1.0, "P[10]"),
        ];
        for (idx, want, name) in expected_zero_or_one {
            if (p[idx] - want).abs() > KITTI_STRUCTURE_TOLERANCE {
                return Err(DataError::parse(
                    path,
                    line_no,
                    format!(
                        "'{KEY}' {name} = {}; expected {want} (a pinhole [fx 0 cx tx; 0 fy cy ty; 0 0 1 tz])",
                        p[idx]
                    ),
                ));
            }
        }
        found = Some((line_no, p));
    }
    let Some((line_no, p)) = found else {
        return Err(DataError::parse(
            path,
            0,
            format!("no '{KEY}' row; expected a line '{KEY}' followed by 12 numbers (3x4 projection matrix of the left camera)"),
        ));
    };
    let camera = PinholeCamera::new(p[0], p[5], p[2], p[6], width, height, Distortion::None);
    camera.map_err(|e| match e {
        GeomError::InvalidCamera(m) => DataError::parse(path, line_no, format!("'{KEY}' {m}")),
        other => DataError::Geom(other),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const KITTI: &str = "P0: 7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 0.000000000000e+00 0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\nP1: 7.070912000000e+02 0.000000000000e+00 6.018873000000e+02 -3.798145000000e+02 0.000000000000e+00 7.070912000000e+02 1.831104000000e+02 0.000000000000e+00 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00\n";

    #[test]
    fn parses_kitti_calib() {
        let cam = parse_kitti_calib(KITTI, Path::new("calib.txt"), 1226, 370).unwrap();
        assert_eq!(
            (cam.fx, cam.fy, cam.cx, cam.cy),
            (707.0912, 707.0912, 601.8873, 183.1104)
        );
        assert_eq!((cam.width, cam.height), (1226, 370));
        assert_eq!(cam.distortion, Distortion::None);
        // The row may come after others.
        let swapped: String = KITTI.lines().rev().map(|l| format!("{l}\n")).collect();
        let cam2 = parse_kitti_calib(&swapped, Path::new("c"), 1226, 370).unwrap();
        assert_eq!(cam, cam2);
    }

    #[test]
    fn kitti_errors_name_file_and_line() {
        let p = Path::new("seq/calib.txt");
        let parse = |t: &str| parse_kitti_calib(t, p, 1226, 370).unwrap_err().to_string();
        let p1_only: String = KITTI.lines().skip(1).collect();
        let e = parse(&p1_only);
        assert!(e.starts_with("seq/calib.txt:0: no 'P0:' row"), "{e}");
        let e = parse("P1: 1 2\nP0: 1 0 2 0 0 1 3 0 0 0 1\n");
        assert!(
            e.starts_with("seq/calib.txt:2: 'P0:' row has 11 values; expected 12"),
            "{e}"
        );
        let e = parse("P0: 1 0 2 0 0 1 x3 0 0 0 1 0\n");
        assert!(
            e.starts_with("seq/calib.txt:1: 'P0:' value 7: 'x3' is not a finite number"),
            "{e}"
        );
        let e = parse("P0: 1 0 2 0 0 1 3 0 0 0 1 0\nP0: 1 0 2 0 0 1 3 0 0 0 1 0\n");
        assert!(e.starts_with("seq/calib.txt:2: second 'P0:' row"), "{e}");
        let e = parse("P0: 1 0.5 2 0 0 1 3 0 0 0 1 0\n");
        assert!(e.contains(":1: 'P0:' skew P[1] = 0.5"), "{e}");
        let e = parse("P0: -1 0 2 0 0 1 3 0 0 0 1 0\n");
        assert!(e.starts_with("seq/calib.txt:1: 'P0:' fx = -1"), "{e}");
        let e = parse_kitti_calib(KITTI, p, 0, 370).unwrap_err().to_string();
        assert!(e.starts_with("invalid camera: image size 0x370"), "{e}");
        let e = read_kitti_calib(Path::new("/nonexistent/calib.txt"), 1, 1).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("cannot read /nonexistent/calib.txt"),
            "{e}"
        );
    }
}
