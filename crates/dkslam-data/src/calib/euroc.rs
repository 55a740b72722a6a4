//! The EuRoC MAV camera description `mav0/cam0/sensor.yaml` (Kalibr's layout): pinhole
//! intrinsics, radial-tangential distortion, image size, rate and the extrinsics `T_BS`.

use std::path::Path;

use dkslam_geom::{Distortion, GeomError, PinholeCamera, Se3};
use nalgebra::{Matrix3, Matrix4};

use super::{parse_finite, read_text, yaml};
use crate::{DataError, Result};

/// Tolerance on the orthonormality of the rotation block and on the last row `0 0 0 1` of an
/// EuRoC `T_BS` matrix.
const T_BS_TOLERANCE: f64 = 1e-6;

/// A camera read from an EuRoC `sensor.yaml`, with its extrinsics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EurocCameraInfo {
    /// The intrinsics, image size and distortion.
    pub camera: PinholeCamera,
    /// `T_BS`: maps points from the camera (sensor) frame into the body (IMU) frame.
    pub body_from_cam: Se3,
    /// `rate_hz`, when the file gives it.
    pub rate_hz: Option<f64>,
}

/// Reads a EuRoC MAV camera description (`mav0/cam0/sensor.yaml`).
///
/// # Errors
/// [`DataError::Read`] when the file cannot be read, and those of [`parse_euroc_sensor_yaml`].
pub fn read_euroc_sensor_yaml(path: &Path) -> Result<EurocCameraInfo> {
    let text = read_text(path)?;
    parse_euroc_sensor_yaml(&text, path)
}

/// Parses an EuRoC `sensor.yaml`: `camera_model: pinhole`, `intrinsics: [fu, fv, cu, cv]`,
/// `resolution: [width, height]`, `distortion_model: radial-tangential` (also `radtan`,
/// `plumb_bob`, or `none`) with `distortion_coefficients: [k1, k2, p1, p2]` (optionally `k3`
/// fifth), the 4x4 `T_BS` block (`rows`, `cols`, `data`) and the optional `rate_hz`.
///
/// Only the YAML subset these files use is read: an optional `%YAML` directive, `#`
/// comments, `key: value` lines, nested blocks by indentation, and flow lists `[a, b]` that
/// may span several lines. `path` is only used in error messages.
///
/// # Errors
/// [`DataError::Parse`] naming the file, the line and the field for YAML it does not
/// understand, a missing field, a value of the wrong kind or count, an unsupported
/// `camera_model` or `distortion_model`, or a `T_BS` that is not a rigid transform.
pub fn parse_euroc_sensor_yaml(text: &str, path: &Path) -> Result<EurocCameraInfo> {
    let doc = yaml::parse(text, path)?;
    let fields = Fields {
        path,
        entries: &doc,
    };

    if let Some(e) = fields.get("sensor_type") {
        let t = fields.scalar(e, "'camera'")?;
        if t != "camera" {
            return Err(field_error(
                path,
                e,
                format!("'{t}' is not supported; expected 'camera'"),
            ));
        }
    }
    let model_entry = fields.require("camera_model", "'pinhole'")?;
    let model = fields.scalar(model_entry, "'pinhole'")?;
    if model != "pinhole" {
        return Err(field_error(
            path,
            model_entry,
            format!("camera model '{model}' is not supported; expected 'pinhole'"),
        ));
    }

    let intr_entry = fields.require("intrinsics", "[fu, fv, cu, cv]")?;
    let intr = fields.numbers(intr_entry, &[4], "[fu, fv, cu, cv]")?;
    let res_entry = fields.require("resolution", "[width, height]")?;
    let res = fields.numbers(res_entry, &[2], "[width, height]")?;
    let mut size = [0u32; 2];
    for (slot, v) in size.iter_mut().zip(&res) {
        if !(v.fract() == 0.0 && *v >= 1.0 && *v <= f64::from(u32::MAX)) {
            return Err(field_error(
                path,
                res_entry,
                format!("{v} is not a valid image dimension; expected positive integers [width, height]"),
            ));
        }
        // Checked just above: an integer in 1..=u32::MAX.
        *slot = *v as u32;
    }

    let distortion = fields.distortion()?;
    let camera = PinholeCamera::new(
        intr[0], intr[1], intr[2], intr[3], size[0], size[1], distortion,
    )
    .map_err(|e| match e {
        GeomError::InvalidCamera(m) => field_error(path, intr_entry, m),
        other => DataError::Geom(other),
    })?;

    let body_from_cam = fields.t_bs()?;

    let rate_hz = match fields.get("rate_hz") {
        None => None,
        Some(e) => {
            let v = fields.numbers_or_scalar(e, "a positive number")?;
            if v <= 0.0 {
                return Err(field_error(
                    path,
                    e,
                    format!("{v}: expected a positive rate in Hz"),
                ));
            }
            Some(v)
        }
    };

    Ok(EurocCameraInfo {
        camera,
        body_from_cam,
        rate_hz,
    })
}

fn field_error(path: &Path, entry: &yaml::Entry, message: impl std::fmt::Display) -> DataError {
    DataError::parse(
        path,
        entry.line,
        format!("field '{}': {message}", entry.key),
    )
}

/// Typed access to the top-level fields of a parsed `sensor.yaml`.
struct Fields<'a> {
    path: &'a Path,
    entries: &'a [yaml::Entry],
}

impl<'a> Fields<'a> {
    fn get(&self, key: &str) -> Option<&'a yaml::Entry> {
        yaml::find(self.entries, key)
    }

    fn require(&self, key: &str, expected: &str) -> Result<&'a yaml::Entry> {
        self.get(key).ok_or_else(|| {
            DataError::parse(
                self.path,
                0,
                format!("missing field '{key}' (expected {expected})"),
            )
        })
    }

    fn scalar(&self, entry: &'a yaml::Entry, expected: &str) -> Result<&'a str> {
        match &entry.node {
            yaml::Node::Scalar(s) if !s.is_empty() => Ok(s),
            _ => Err(field_error(
                self.path,
                entry,
                format!("expected a single value {expected}"),
            )),
        }
    }

    fn numbers(&self, entry: &yaml::Entry, counts: &[usize], expected: &str) -> Result<Vec<f64>> {
        let yaml::Node::List(items) = &entry.node else {
            return Err(field_error(
                self.path,
                entry,
                format!("expected a list {expected}"),
            ));
        };
        if !counts.contains(&items.len()) {
            let counts: Vec<String> = counts.iter().map(ToString::to_string).collect();
            return Err(field_error(
                self.path,
                entry,
                format!(
                    "{} values; expected {} numbers {expected}",
                    items.len(),
                    counts.join(" or ")
                ),
            ));
        }
        items
            .iter()
            .enumerate()
            .map(|(k, s)| {
                parse_finite(s).ok_or_else(|| {
                    field_error(
                        self.path,
                        entry,
                        format!(
                            "value {}: '{s}' is not a finite number (expected {expected})",
                            k + 1
                        ),
                    )
                })
            })
            .collect()
    }

    fn numbers_or_scalar(&self, entry: &yaml::Entry, expected: &str) -> Result<f64> {
        let s = self.scalar(entry, expected)?;
        parse_finite(s).ok_or_else(|| {
            field_error(
                self.path,
                entry,
                format!("'{s}' is not a finite number (expected {expected})"),
            )
        })
    }

    fn distortion(&self) -> Result<Distortion> {
        const EXPECTED: &str = "[k1, k2, p1, p2] or [k1, k2, p1, p2, k3]";
        let coeffs = self.get("distortion_coefficients");
        let Some(model_entry) = self.get("distortion_model") else {
            return match coeffs {
                None => Ok(Distortion::None),
                Some(c) => Err(field_error(
                    self.path,
                    c,
                    "given without 'distortion_model' (expected distortion_model: radial-tangential)",
                )),
            };
        };
        let model = self.scalar(model_entry, "'radial-tangential'")?;
        match model {
            "radial-tangential" | "radtan" | "plumb_bob" => {
                let c_entry = self.require("distortion_coefficients", EXPECTED)?;
                let c = self.numbers(c_entry, &[4, 5], EXPECTED)?;
                Ok(Distortion::RadTan {
                    k1: c[0],
                    k2: c[1],
                    p1: c[2],
                    p2: c[3],
                    k3: c.get(4).copied().unwrap_or(0.0),
                })
            }
            "none" => Ok(Distortion::None),
            other => Err(field_error(
                self.path,
                model_entry,
                format!("distortion model '{other}' is not supported; expected 'radial-tangential' (or 'radtan', 'plumb_bob', 'none')"),
            )),
        }
    }

    fn t_bs(&self) -> Result<Se3> {
        const EXPECTED: &str = "a block with rows: 4, cols: 4 and data: [16 numbers, row-major]";
        let entry = self.require("T_BS", EXPECTED)?;
        let yaml::Node::Map(children) = &entry.node else {
            return Err(field_error(
                self.path,
                entry,
                format!("expected {EXPECTED}"),
            ));
        };
        let sub = Fields {
            path: self.path,
            entries: children,
        };
        for key in ["rows", "cols"] {
            let e = sub.get(key).ok_or_else(|| {
                field_error(
                    self.path,
                    entry,
                    format!("missing '{key}' (expected {EXPECTED})"),
                )
            })?;
            let v = sub.numbers_or_scalar(e, "4")?;
            if v != 4.0 {
                return Err(DataError::parse(
                    self.path,
                    e.line,
                    format!("field 'T_BS.{key}': {v}; expected 4"),
                ));
            }
        }
        let data_entry = sub.get("data").ok_or_else(|| {
            field_error(
                self.path,
                entry,
                format!("missing 'data' (expected {EXPECTED})"),
            )
        })?;
        let data = sub
            .numbers(data_entry, &[16], "(the 4x4 matrix, row-major)")
            .map_err(|e| match e {
                DataError::Parse {
                    path,
                    line,
                    message,
                } => DataError::Parse {
                    path,
                    line,
                    message: message.replacen("field 'data'", "field 'T_BS.data'", 1),
                },
                other => other,
            })?;
        let m = Matrix4::from_row_slice(&data);
        let t_err = |message: String| {
            DataError::parse(
                self.path,
                data_entry.line,
                format!("field 'T_BS.data': {message}"),
            )
        };
        let last_row = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        let want = [0.0, 0.0, 0.0, 1.0];
        if last_row
            .iter()
            .zip(want)
            .any(|(a, b)| (a - b).abs() > T_BS_TOLERANCE)
        {
            return Err(t_err(format!(
                "last row is {last_row:?}; expected [0, 0, 0, 1]"
            )));
        }
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let ortho_err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if ortho_err.is_nan() || ortho_err > T_BS_TOLERANCE || r.determinant() <= 0.0 {
            return Err(t_err(format!(
                "the rotation block is not a rotation (|R^T R - I| = {ortho_err:e}, det = {}); expected an orthonormal matrix with det +1",
                r.determinant()
            )));
        }
        Ok(Se3::from_matrix(&m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EUROC: &str = "%YAML:1.0
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
";

    #[test]
    fn parses_euroc_sensor_yaml() {
        let info = parse_euroc_sensor_yaml(EUROC, Path::new("sensor.yaml")).unwrap();
        let c = info.camera;
        assert_eq!(
            (c.fx, c.fy, c.cx, c.cy, c.width, c.height),
            (458.654, 457.296, 367.215, 248.375, 752, 480)
        );
        assert!(matches!(c.distortion, Distortion::RadTan { .. }));
        let want = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0];
        assert_eq!(c.distortion.coefficients(), want);
        assert_eq!(info.rate_hz, Some(20.0));
        let m = info.body_from_cam.to_matrix();
        assert!((m[(0, 1)] + 0.999880929698).abs() < 1e-9);
        assert!((m[(1, 3)] + 0.064676986768).abs() < 1e-15);
        assert!((m[(2, 0)] + 0.0257744366974).abs() < 1e-9);
    }

    fn euroc_error(text: &str) -> String {
        parse_euroc_sensor_yaml(text, Path::new("cam0/sensor.yaml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn euroc_errors_name_file_line_and_field() {
        let cases = [
            ("intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\n", "", "cam0/sensor.yaml:0: missing field 'intrinsics' (expected [fu, fv, cu, cv])"),
            ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296, 367.215]", "cam0/sensor.yaml:19: field 'intrinsics': 3 values; expected 4 numbers"),
            ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: [458.654, 457.296, abc, 248.375]", "cam0/sensor.yaml:19: field 'intrinsics': value 3: 'abc' is not a finite number"),
            ("intrinsics: [458.654, 457.296, 367.215, 248.375]", "intrinsics: 458.654", "cam0/sensor.yaml:19: field 'intrinsics': expected a list"),
            ("intrinsics: [458.654,", "intrinsics: [-458.654,", "cam0/sensor.yaml:19: field 'intrinsics': fx = -458.654"),
            ("camera_model: pinhole", "camera_model: omni", "cam0/sensor.yaml:18: field 'camera_model': camera model 'omni' is not supported; expected 'pinhole'"),
            ("camera_model: pinhole\n", "", "cam0/sensor.yaml:0: missing field 'camera_model'"),
            ("distortion_model: radial-tangential", "distortion_model: equidistant", "cam0/sensor.yaml:20: field 'distortion_model': distortion model 'equidistant' is not supported"),
            ("distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]", "distortion_coefficients: [-0.28340811, 0.07395907]", "cam0/sensor.yaml:21: field 'distortion_coefficients': 2 values; expected 4 or 5 numbers"),
            ("resolution: [752, 480]", "resolution: [752.5, 480]", "cam0/sensor.yaml:17: field 'resolution': 752.5 is not a valid image dimension"),
            ("rate_hz: 20", "rate_hz: -2", "cam0/sensor.yaml:16: field 'rate_hz': -2: expected a positive rate"),
            ("sensor_type: camera", "sensor_type: imu", "cam0/sensor.yaml:3: field 'sensor_type': 'imu' is not supported"),
            ("  rows: 4", "  rows: 3", "cam0/sensor.yaml:9: field 'T_BS.rows': 3; expected 4"),
            ("  rows: 4\n", "", "cam0/sensor.yaml:7: field 'T_BS': missing 'rows'"),
            ("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0]", "cam0/sensor.yaml:10: field 'T_BS.data': 15 values; expected 16 numbers"),
            ("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.5, 1.0]", "cam0/sensor.yaml:10: field 'T_BS.data': last row"),
            ("0.0148655429818, -0.999880929698", "0.5, -0.999880929698", "cam0/sensor.yaml:10: field 'T_BS.data': the rotation block is not a rotation"),
            ("T_BS:\n  cols: 4\n  rows: 4\n  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,\n         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,\n        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,\n         0.0, 0.0, 0.0, 1.0]\n", "", "cam0/sensor.yaml:0: missing field 'T_BS'"),
            ("  data: [", "  data: 1\n  x: [", "cam0/sensor.yaml:10: field 'T_BS.data': expected a list"),
        ];
        for (from, to, want) in cases {
            assert!(EUROC.contains(from), "{from}");
            let text = EUROC.replacen(from, to, 1);
            let e = euroc_error(&text);
            assert!(
                e.starts_with(want),
                "replacing {from:?}:\n got  {e}\n want {want}"
            );
        }
    }

    #[test]
    fn euroc_distortion_variants() {
        let five = EUROC.replace("1.76187114e-05]", "1.76187114e-05, 0.01]");
        let info = parse_euroc_sensor_yaml(&five, Path::new("s")).unwrap();
        assert_eq!(info.camera.distortion.coefficients()[4], 0.01);
        let none = EUROC
            .replace("distortion_model: radial-tangential\n", "")
            .replace(
                "distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n",
                "",
            );
        let info = parse_euroc_sensor_yaml(&none, Path::new("s")).unwrap();
        assert_eq!(info.camera.distortion, Distortion::None);
        let e = euroc_error(&EUROC.replace("distortion_model: radial-tangential\n", ""));
        assert!(
            e.contains("field 'distortion_coefficients': given without 'distortion_model'"),
            "{e}"
        );
        let no_rate = EUROC.replace("rate_hz: 20\n", "");
        let info = parse_euroc_sensor_yaml(&no_rate, Path::new("s")).unwrap();
        assert_eq!(info.rate_hz, None);
    }
}
