//! Bundle Adjustment in the Large (BAL) problem files.
//!
//! Format: `num_cameras num_points num_observations`, then one line per observation
//! `camera point x y`, then 9 numbers per camera (Rodrigues rotation, translation, `f`, `k1`,
//! `k2`) and 3 per point, whitespace-separated. The camera maps world to camera
//! (`P = R X + t`) and looks down `-z` ([`crate::Intrinsics::Bal`]).

use std::fmt::Write as _;
use std::path::Path;

use dkslam_geom::{so3, Se3};
use nalgebra::{Vector2, Vector3};

use super::{read_text, write_atomically, Tokens};
use crate::error::{BaError, Result};
use crate::problem::{BaProblem, Camera, CameraIndex, Intrinsics, PointIndex};

/// Reads a BAL file; every camera's pose and intrinsics are variable.
pub fn read_bal(path: &Path) -> Result<BaProblem> {
    parse_bal(&read_text(path)?, path)
}

/// Parses BAL text (`path` only names the source in errors).
pub fn parse_bal(text: &str, path: &Path) -> Result<BaProblem> {
    let mut t = Tokens::new(text, path);
    let n_cams = t.usize("the number of cameras")?;
    let n_pts = t.usize("the number of points")?;
    let n_obs = t.usize("the number of observations")?;
    let mut problem = BaProblem::new();
    let mut observations = Vec::with_capacity(n_obs.min(1 << 24));
    for k in 0..n_obs {
        let c = t.usize("an observation's camera index")?;
        if c >= n_cams {
            return Err(t.error(format!(
                "observation {k}: camera {c} out of range ({n_cams} cameras)"
            )));
        }
        let p = t.usize("an observation's point index")?;
        if p >= n_pts {
            return Err(t.error(format!(
                "observation {k}: point {p} out of range ({n_pts} points)"
            )));
        }
        let x = t.f64("an observation's x")?;
        let y = t.f64("an observation's y")?;
        observations.push((c, p, Vector2::new(x, y)));
    }
    for _ in 0..n_cams {
        let mut v = [0.0; 9];
        for (i, x) in v.iter_mut().enumerate() {
            *x = t.f64(["rx", "ry", "rz", "tx", "ty", "tz", "f", "k1", "k2"][i])?;
        }
        let rotation = so3::exp(&Vector3::new(v[0], v[1], v[2]));
        let mut cam = Camera::new(
            Se3::new(rotation, Vector3::new(v[3], v[4], v[5])),
            Intrinsics::Bal {
                f: v[6],
                k1: v[7],
                k2: v[8],
            },
        );
        cam.intrinsics_fixed = false;
        problem.add_camera(cam);
    }
    for _ in 0..n_pts {
        let x = t.f64("a point's x")?;
        let y = t.f64("a point's y")?;
        let z = t.f64("a point's z")?;
        problem.add_point(Vector3::new(x, y, z));
    }
    if !t.at_end() {
        return Err(t.error("unexpected data after the last point"));
    }
    for (c, p, px) in observations {
        problem.add_observation(CameraIndex(c), PointIndex(p), px);
    }
    Ok(problem)
}

/// Writes a problem whose cameras all use [`Intrinsics::Bal`] (atomically: temporary file and
/// rename). Observation information is not part of the format and is dropped.
pub fn write_bal(problem: &BaProblem, path: &Path) -> Result<()> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} {} {}",
        problem.cameras.len(),
        problem.points.len(),
        problem.observations.len()
    );
    for o in &problem.observations {
        let _ = writeln!(
            s,
            "{} {} {:.17e} {:.17e}",
            o.camera.0, o.point.0, o.pixel.x, o.pixel.y
        );
    }
    for (i, c) in problem.cameras.iter().enumerate() {
        let Intrinsics::Bal { f, k1, k2 } = c.intrinsics else {
            return Err(BaError::InvalidProblem(format!(
                "camera {i}: only BAL intrinsics can be written to a BAL file"
            )));
        };
        let r = so3::log(&c.cam_from_world.rotation);
        let t = c.cam_from_world.translation;
        for v in [r.x, r.y, r.z, t.x, t.y, t.z, f, k1, k2] {
            let _ = writeln!(s, "{v:.17e}");
        }
    }
    for p in &problem.points {
        for v in p.point_in_world.iter() {
            let _ = writeln!(s, "{v:.17e}");
        }
    }
    write_atomically(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = "1 2 2\n0 0 -1.0 2.0\n0 1 3.5 -4.25\n0.1\n-0.2\n0.3\n1\n2\n3\n500\n-0.01\n0.001\n1 2 3\n4 5 6\n";

    #[test]
    fn parses_and_round_trips() {
        let p = parse_bal(TINY, Path::new("tiny.txt")).expect("valid");
        assert_eq!(
            (p.cameras.len(), p.points.len(), p.observations.len()),
            (1, 2, 2)
        );
        assert_eq!(p.observations[1].pixel, Vector2::new(3.5, -4.25));
        let dir = tempfile::tempdir().expect("tempdir");
        let out = dir.path().join("round.txt");
        write_bal(&p, &out).expect("write");
        let q = read_bal(&out).expect("read back");
        assert_eq!(p.observations, q.observations);
        assert_eq!(p.points, q.points);
        let (a, b) = (&p.cameras[0], &q.cameras[0]);
        assert!((a.cam_from_world.translation - b.cam_from_world.translation).norm() < 1e-15);
        assert!(
            a.cam_from_world
                .rotation
                .angle_to(&b.cam_from_world.rotation)
                < 1e-12
        );
        assert_eq!(a.intrinsics, b.intrinsics);
    }

    #[test]
    fn errors_name_the_line() {
        let bad = TINY.replace("3.5", "abc");
        let e = parse_bal(&bad, Path::new("bad.txt"))
            .expect_err("bad number")
            .to_string();
        assert!(e.starts_with("bad.txt:3:") && e.contains("abc"), "{e}");
        let truncated = &TINY[..TINY.len() - 8];
        let e = parse_bal(truncated, Path::new("t.txt"))
            .expect_err("truncated")
            .to_string();
        assert!(e.contains("end of file"), "{e}");
        let e = parse_bal("1 1 1\n3 0 1 1\n", Path::new("i.txt"))
            .expect_err("index")
            .to_string();
        assert!(e.contains("camera 3 out of range"), "{e}");
    }
}
