//! Trajectory files: TUM (`t tx ty tz qx qy qz qw`), KITTI (12 numbers of the 3x4 `world_from_cam`
//! per line, optionally preceded by a frame index) and EuRoC CSV (`timestamp_ns,px,py,pz,qw,qx,qy,qz`).
//!
//! Poses are kept as the homogeneous 4x4 matrices read from the file, unmodified, so that metrics
//! reproduce the reference tools (which do not re-orthonormalise KITTI rotations) bit for bit.
//! Timestamps are integer nanoseconds, parsed exactly from the decimal text.

use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

use dkslam_geom::{Se3, Vector3};
use nalgebra::{Matrix3, Matrix4, Quaternion, Rotation3, UnitQuaternion};

use crate::{DataError, Result};

/// One pose of a trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajPose {
    /// Frame index: the index column of a KITTI file, otherwise the 0-based order in the file.
    pub frame: u64,
    /// Timestamp in nanoseconds, when the format has one.
    pub timestamp_ns: Option<i64>,
    /// The homogeneous `world_from_cam` matrix.
    pub world_from_cam: Matrix4<f64>,
}

impl TrajPose {
    /// The camera position in the world frame.
    pub fn position(&self) -> Vector3<f64> {
        self.world_from_cam.fixed_view::<3, 1>(0, 3).into_owned()
    }

    /// The pose projected onto SE(3) (the rotation block is re-orthonormalised).
    pub fn se3(&self) -> Se3 {
        Se3::from_matrix(&self.world_from_cam)
    }

    /// Timestamp in seconds, if any.
    pub fn timestamp_s(&self) -> Option<f64> {
        self.timestamp_ns.map(|t| t as f64 * 1e-9)
    }
}

/// A sequence of poses in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// The poses.
    pub poses: Vec<TrajPose>,
    /// Whether the frame indices were given explicitly (a KITTI file with an index column, as
    /// kitti-odom-eval accepts) rather than implied by the line order.
    pub explicit_frames: bool,
}

impl Trajectory {
    /// A trajectory from SE(3) poses with frame indices and optional timestamps.
    pub fn from_se3(poses: impl IntoIterator<Item = (u64, Option<i64>, Se3)>) -> Self {
        Self {
            poses: poses
                .into_iter()
                .map(|(frame, timestamp_ns, p)| TrajPose {
                    frame,
                    timestamp_ns,
                    world_from_cam: p.to_matrix(),
                })
                .collect(),
            explicit_frames: false,
        }
    }

    /// A trajectory from one `(timestamp_ns, pose)` entry per frame, such as a map's
    /// trajectory: entry `i` is frame `i`, and the frames without a pose are left out.
    pub fn from_frame_poses(poses: impl IntoIterator<Item = (i64, Option<Se3>)>) -> Self {
        Self::from_se3(
            poses
                .into_iter()
                .enumerate()
                .filter_map(|(i, (t, p))| p.map(|p| (i as u64, Some(t), p))),
        )
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Camera positions in file order.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(TrajPose::position).collect()
    }

    /// The 4x4 matrices in file order.
    pub fn matrices(&self) -> Vec<Matrix4<f64>> {
        self.poses.iter().map(|p| p.world_from_cam).collect()
    }

    /// Whether every pose carries a timestamp.
    pub fn has_timestamps(&self) -> bool {
        !self.poses.is_empty() && self.poses.iter().all(|p| p.timestamp_ns.is_some())
    }

    /// Total path length (sum of distances between consecutive positions), metres.
    pub fn path_length(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].position() - w[0].position()).norm())
            .sum()
    }

    /// Attaches timestamps (for example from KITTI `times.txt`) in order.
    ///
    /// # Errors
    /// [`DataError::Mismatch`] when the counts differ.
    pub fn with_timestamps(mut self, timestamps_ns: &[i64]) -> Result<Self> {
        if timestamps_ns.len() != self.poses.len() {
            return Err(DataError::Mismatch(format!(
                "{} timestamps for {} poses",
                timestamps_ns.len(),
                self.poses.len()
            )));
        }
        for (p, t) in self.poses.iter_mut().zip(timestamps_ns) {
            p.timestamp_ns = Some(*t);
        }
        Ok(self)
    }
}

/// The trajectory file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TrajectoryFormat {
    /// TUM RGB-D: `timestamp_s tx ty tz qx qy qz qw`.
    Tum,
    /// KITTI odometry: 12 numbers (3x4 row-major), one line per frame; an optional leading frame index.
    Kitti,
    /// EuRoC CSV: `timestamp_ns,px,py,pz,qw,qx,qy,qz[,...]`.
    Euroc,
}

impl FromStr for TrajectoryFormat {
    type Err = DataError;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "tum" => Ok(Self::Tum),
            "kitti" => Ok(Self::Kitti),
            "euroc" | "csv" => Ok(Self::Euroc),
            other => Err(DataError::Invalid(format!(
                "unknown trajectory format '{other}': expected tum, kitti or euroc"
            ))),
        }
    }
}

impl std::fmt::Display for TrajectoryFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Tum => "tum",
            Self::Kitti => "kitti",
            Self::Euroc => "euroc",
        })
    }
}

/// Tells a trajectory file's format: EuRoC for a `.csv` file or comma-separated values, else
/// by the column count of the first data line (TUM 8, KITTI 12 or 13).
///
/// # Errors
/// I/O errors; [`DataError::Parse`] for a file without data lines or with another column count.
pub fn detect_format(path: &Path) -> Result<TrajectoryFormat> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        return Ok(TrajectoryFormat::Euroc);
    }
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let Some((index, line)) = text
        .lines()
        .map(str::trim)
        .enumerate()
        .find(|(_, l)| !l.is_empty() && !l.starts_with('#'))
    else {
        return Err(DataError::Parse {
            path: path.to_path_buf(),
            line: 0,
            message: "no data lines".into(),
        });
    };
    if line.contains(',') {
        return Ok(TrajectoryFormat::Euroc);
    }
    match line.split_whitespace().count() {
        8 => Ok(TrajectoryFormat::Tum),
        12 | 13 => Ok(TrajectoryFormat::Kitti),
        n => Err(DataError::Parse {
            path: path.to_path_buf(),
            line: index + 1,
            message: format!(
                "cannot tell the format from {n} columns (TUM has 8, KITTI 12 or 13); pass --format"
            ),
        }),
    }
}

/// Reads a trajectory file.
///
/// # Errors
/// I/O errors, and [`DataError::Parse`] naming the file and line for a wrong column count, a
/// number that does not parse, a non-finite value or a zero quaternion.
pub fn read_trajectory(path: &Path, format: TrajectoryFormat) -> Result<Trajectory> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    parse_trajectory(&text, path, format)
}

/// Parses trajectory text; `path` is only used in error messages.
///
/// # Errors
/// As [`read_trajectory`].
pub fn parse_trajectory(text: &str, path: &Path, format: TrajectoryFormat) -> Result<Trajectory> {
    let mut poses = Vec::new();
    let mut explicit_frames = false;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("//") {
            continue;
        }
        let order = poses.len() as u64;
        let pose = match format {
            TrajectoryFormat::Tum => parse_tum_line(line, path, line_no, order)?,
            TrajectoryFormat::Kitti => {
                let (pose, indexed) = parse_kitti_line(line, path, line_no, order)?;
                if !poses.is_empty() && indexed != explicit_frames {
                    return Err(DataError::parse(
                        path,
                        line_no,
                        "lines mix 12 and 13 columns; use a frame index on every line or on none",
                    ));
                }
                explicit_frames = indexed;
                pose
            }
            TrajectoryFormat::Euroc => {
                // A header line without '#' (some tools write one) is skipped if it is the first.
                if poses.is_empty() && line.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                {
                    continue;
                }
                parse_euroc_line(line, path, line_no, order)?
            }
        };
        poses.push(pose);
    }
    if poses.is_empty() {
        return Err(DataError::parse(
            path,
            0,
            format!("no poses found (expected {format} trajectory lines)"),
        ));
    }
    if format == TrajectoryFormat::Kitti {
        for w in poses.windows(2) {
            if w[1].frame <= w[0].frame {
                return Err(DataError::parse(
                    path,
                    0,
                    format!(
                        "frame indices must increase: frame {} follows frame {}",
                        w[1].frame, w[0].frame
                    ),
                ));
            }
        }
    }
    Ok(Trajectory {
        poses,
        explicit_frames,
    })
}

fn parse_numbers(fields: &[&str], first_col: usize, path: &Path, line: usize) -> Result<Vec<f64>> {
    fields
        .iter()
        .enumerate()
        .map(|(col, f)| {
            let v: f64 = f.parse().map_err(|_| {
                DataError::parse(
                    path,
                    line,
                    format!("column {}: '{f}' is not a number", col + first_col),
                )
            })?;
            if !v.is_finite() {
                return Err(DataError::parse(
                    path,
                    line,
                    format!("column {}: value '{f}' is not finite", col + first_col),
                ));
            }
            Ok(v)
        })
        .collect()
}

fn pose_from_tq(t: [f64; 3], q_wxyz: [f64; 4], path: &Path, line: usize) -> Result<Matrix4<f64>> {
    let q = Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]);
    let n = q.norm();
    if n < 1e-12 {
        return Err(DataError::parse(path, line, "quaternion has zero norm"));
    }
    let r = UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .into_inner();
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m[(0, 3)] = t[0];
    m[(1, 3)] = t[1];
    m[(2, 3)] = t[2];
    Ok(m)
}

fn parse_tum_line(line: &str, path: &Path, line_no: usize, order: u64) -> Result<TrajPose> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    if fields.len() != 8 {
        return Err(DataError::parse(
            path,
            line_no,
            format!(
                "expected 8 columns (timestamp tx ty tz qx qy qz qw), found {}",
                fields.len()
            ),
        ));
    }
    let ts = parse_seconds_to_ns(fields[0]).ok_or_else(|| {
        DataError::parse(
            path,
            line_no,
            format!("column 1: '{}' is not a timestamp in seconds", fields[0]),
        )
    })?;
    let v = parse_numbers(&fields[1..], 2, path, line_no)?;
    let q_wxyz = [v[6], v[3], v[4], v[5]];
    stamped_pose(order, ts, [v[0], v[1], v[2]], q_wxyz, (path, line_no))
}

/// A timestamped trajectory pose; `(path, line_no)` name its line in errors.
fn stamped_pose(
    order: u64,
    ts: i64,
    t: [f64; 3],
    q_wxyz: [f64; 4],
    (path, line_no): (&Path, usize),
) -> Result<TrajPose> {
    Ok(TrajPose {
        frame: order,
        timestamp_ns: Some(ts),
        world_from_cam: pose_from_tq(t, q_wxyz, path, line_no)?,
    })
}

fn parse_kitti_line(
    line: &str,
    path: &Path,
    line_no: usize,
    order: u64,
) -> Result<(TrajPose, bool)> {
    let fields: Vec<&str> = line.split_whitespace().collect();
    let (frame, nums) = match fields.len() {
        12 => (order, &fields[..]),
        13 => {
            let idx: f64 = fields[0].parse().map_err(|_| {
                DataError::parse(
                    path,
                    line_no,
                    format!("column 1: frame index '{}' is not a number", fields[0]),
                )
            })?;
            if !(idx >= 0.0 && idx.fract() == 0.0 && idx < 1e15) {
                return Err(DataError::parse(
                    path,
                    line_no,
                    format!(
                        "column 1: frame index '{}' is not a non-negative integer",
                        fields[0]
                    ),
                ));
            }
            (idx as u64, &fields[1..])
        }
        n => {
            return Err(DataError::parse(
                path,
                line_no,
                format!(
                "expected 12 numbers (3x4 pose, row-major) or 13 (frame index + pose), found {n}"
            ),
            ))
        }
    };
    let v = parse_numbers(nums, 1 + fields.len() - nums.len(), path, line_no)?;
    let mut m = Matrix4::identity();
    for r in 0..3 {
        for c in 0..4 {
            m[(r, c)] = v[r * 4 + c];
        }
    }
    Ok((
        TrajPose {
            frame,
            timestamp_ns: None,
            world_from_cam: m,
        },
        fields.len() == 13,
    ))
}

fn parse_euroc_line(line: &str, path: &Path, line_no: usize, order: u64) -> Result<TrajPose> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() < 8 {
        return Err(DataError::parse(
            path,
            line_no,
            format!(
                "expected at least 8 comma-separated columns (timestamp_ns,px,py,pz,qw,qx,qy,qz), found {}",
                fields.len()
            ),
        ));
    }
    let ts: i64 = fields[0].parse().map_err(|_| {
        DataError::parse(
            path,
            line_no,
            format!(
                "column 1: '{}' is not an integer timestamp in ns",
                fields[0]
            ),
        )
    })?;
    let v = parse_numbers(&fields[1..8], 2, path, line_no)?;
    let q_wxyz = [v[3], v[4], v[5], v[6]];
    stamped_pose(order, ts, [v[0], v[1], v[2]], q_wxyz, (path, line_no))
}

/// Parses a decimal number of seconds (`1305031102.160407`, `1.4037e+09`, `-0.5`) into integer
/// nanoseconds exactly (rounded half away from zero below 1 ns). `None` if it is not a number.
pub fn parse_seconds_to_ns(s: &str) -> Option<i64> {
    let s = s.trim();
    let (neg, body) = match s.as_bytes().first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    let (mantissa, exponent) = match body.find(['e', 'E']) {
        Some(p) => (&body[..p], body[p + 1..].parse::<i32>().ok()?),
        None => (body, 0),
    };
    let (int_part, frac_part) = match mantissa.find('.') {
        Some(p) => (&mantissa[..p], &mantissa[p + 1..]),
        None => (mantissa, ""),
    };
    if int_part.is_empty() && frac_part.is_empty() {
        return None;
    }
    if !int_part
        .bytes()
        .chain(frac_part.bytes())
        .all(|b| b.is_ascii_digit())
    {
        return None;
    }
    let digits: String = format!("{int_part}{frac_part}");
    let digits = digits.trim_start_matches('0');
    const MAX_DIGITS: usize = 30;
    if digits.len() > MAX_DIGITS {
        // Beyond i128 comfort: fall back to floating point.
        let v: f64 = s.parse().ok()?;
        let ns = (v * 1e9).round();
        return (ns.is_finite() && ns.abs() < i64::MAX as f64).then_some(ns as i64);
    }
    let mut value: i128 = if digits.is_empty() {
        0
    } else {
        digits.parse().ok()?
    };
    // value * 10^(exponent - frac_len + 9) nanoseconds.
    let shift = exponent as i64 - frac_part.len() as i64 + 9;
    if shift >= 0 {
        for _ in 0..shift {
            value = value.checked_mul(10)?;
        }
    } else {
        let mut div: i128 = 1;
        for _ in 0..(-shift) {
            div = div.checked_mul(10)?;
            if div > 10i128.pow(36) {
                return Some(0);
            }
        }
        value = (value + div / 2) / div;
    }
    let v = if neg { -value } else { value };
    i64::try_from(v).ok()
}

/// Formats nanoseconds as decimal seconds with 9 fractional digits.
pub fn format_ns_as_seconds(ns: i64) -> String {
    let sign = if ns < 0 { "-" } else { "" };
    let a = ns.unsigned_abs();
    format!("{sign}{}.{:09}", a / 1_000_000_000, a % 1_000_000_000)
}

fn quaternion_of(m: &Matrix4<f64>) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    (q, m.fixed_view::<3, 1>(0, 3).into_owned())
}

/// Renders a trajectory in the given format (shortest round-trip decimal for every number).
///
/// # Errors
/// [`DataError::Invalid`] when the format needs timestamps and a pose has none.
pub fn format_trajectory(traj: &Trajectory, format: TrajectoryFormat) -> Result<String> {
    let mut out = String::new();
    if format == TrajectoryFormat::Euroc {
        out.push_str("#timestamp [ns],p_x [m],p_y [m],p_z [m],q_w [],q_x [],q_y [],q_z []\n");
    }
    for p in &traj.poses {
        let m = &p.world_from_cam;
        // Writing to a String cannot fail.
        let _ = match format {
            TrajectoryFormat::Kitti => {
                let v: Vec<String> = (0..3)
                    .flat_map(|r| (0..4).map(move |c| (r, c)))
                    .map(|(r, c)| format!("{}", m[(r, c)]))
                    .collect();
                writeln!(out, "{}", v.join(" "))
            }
            TrajectoryFormat::Tum | TrajectoryFormat::Euroc => {
                let ts = p.timestamp_ns.ok_or_else(|| {
                    DataError::Invalid(format!(
                        "frame {} has no timestamp; the {format} format needs one",
                        p.frame
                    ))
                })?;
                let (q, t) = quaternion_of(m);
                if format == TrajectoryFormat::Tum {
                    writeln!(
                        out,
                        "{} {} {} {} {} {} {} {}",
                        format_ns_as_seconds(ts),
                        t.x,
                        t.y,
                        t.z,
                        q.i,
                        q.j,
                        q.k,
                        q.w
                    )
                } else {
                    writeln!(
                        out,
                        "{ts},{},{},{},{},{},{},{}",
                        t.x, t.y, t.z, q.w, q.i, q.j, q.k
                    )
                }
            }
        };
    }
    Ok(out)
}

/// Writes a trajectory file, creating parent directories. The file is written to a temporary
/// name first and renamed, so an existing file is never left half-written.
///
/// # Errors
/// I/O errors naming the file, and those of [`format_trajectory`].
pub fn write_trajectory(path: &Path, traj: &Trajectory, format: TrajectoryFormat) -> Result<()> {
    let text = format_trajectory(traj, format)?;
    crate::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dkslam_geom::Vector6;
    use std::path::PathBuf;

    #[test]
    fn seconds_parse_exactly() {
        assert_eq!(
            parse_seconds_to_ns("1305031102.160407"),
            Some(1_305_031_102_160_407_000)
        );
        assert_eq!(
            parse_seconds_to_ns("1.403715278862139940e+09"),
            Some(1_403_715_278_862_139_940)
        );
        assert_eq!(parse_seconds_to_ns("-0.5"), Some(-500_000_000));
        assert_eq!(parse_seconds_to_ns("7"), Some(7_000_000_000));
        assert_eq!(parse_seconds_to_ns(".25"), Some(250_000_000));
        assert_eq!(parse_seconds_to_ns("1e-10"), Some(0));
        assert_eq!(parse_seconds_to_ns("0.0000000015"), Some(2));
        assert_eq!(parse_seconds_to_ns("abc"), None);
        assert_eq!(parse_seconds_to_ns("1.2.3"), None);
        assert_eq!(parse_seconds_to_ns(""), None);
        assert_eq!(
            format_ns_as_seconds(1_305_031_102_160_407_000),
            "1305031102.160407000"
        );
        assert_eq!(format_ns_as_seconds(-1), "-0.000000001");
    }

    fn sample() -> Trajectory {
        Trajectory::from_se3((0..5).map(|i| {
            let f = i as f64;
            (
                i,
                Some(1_000_000_000 + i as i64 * 33_333_333),
                Se3::exp(&Vector6::new(
                    f,
                    0.1 * f,
                    -0.2 * f,
                    0.01 * f,
                    0.2 * f,
                    -0.05 * f,
                )),
            )
        }))
    }

    #[test]
    fn round_trips_every_format() {
        let t = sample();
        for format in [
            TrajectoryFormat::Tum,
            TrajectoryFormat::Kitti,
            TrajectoryFormat::Euroc,
        ] {
            let text = format_trajectory(&t, format).unwrap();
            let back = parse_trajectory(&text, &PathBuf::from("<mem>"), format).unwrap();
            assert_eq!(back.len(), t.len());
            for (a, b) in t.poses.iter().zip(&back.poses) {
                assert!(
                    (a.world_from_cam - b.world_from_cam).norm() < 1e-12,
                    "{format}"
                );
                assert_eq!(a.frame, b.frame);
                if format != TrajectoryFormat::Kitti {
                    assert_eq!(a.timestamp_ns, b.timestamp_ns);
                }
            }
        }
    }

    #[test]
    fn errors_name_file_line_and_column() {
        let p = PathBuf::from("traj.txt");
        let e = parse_trajectory("1 2 3\n", &p, TrajectoryFormat::Kitti).unwrap_err();
        assert!(e.to_string().starts_with("traj.txt:1:"), "{e}");
        assert!(e.to_string().contains("found 3"), "{e}");
        let e =
            parse_trajectory("# c\n0 0 0 0 0 0 0 nan\n", &p, TrajectoryFormat::Tum).unwrap_err();
        assert!(e.to_string().contains("traj.txt:2: column 8"), "{e}");
        let e = parse_trajectory("0 0 0 0 0 0 0 0\n", &p, TrajectoryFormat::Tum).unwrap_err();
        assert!(e.to_string().contains("zero norm"), "{e}");
        let e = parse_trajectory("\n# only comments\n", &p, TrajectoryFormat::Tum).unwrap_err();
        assert!(e.to_string().contains("no poses"), "{e}");
        let e = parse_trajectory("12,a,0,0,1,0,0,0\n", &p, TrajectoryFormat::Euroc).unwrap_err();
        assert!(e.to_string().contains("traj.txt:1: column 2"), "{e}");
        let two = "3 1 0 0 0 0 1 0 0 0 0 1 0\n2 1 0 0 0 0 1 0 0 0 0 1 0\n";
        let e = parse_trajectory(two, &p, TrajectoryFormat::Kitti).unwrap_err();
        assert!(e.to_string().contains("must increase"), "{e}");
    }

    #[test]
    fn kitti_index_column_is_kept() {
        let text = "2 1 0 0 0 0 1 0 0 0 0 1 0\n5 1 0 0 1 0 1 0 0 0 0 1 0\n";
        let t = parse_trajectory(text, &PathBuf::from("x"), TrajectoryFormat::Kitti).unwrap();
        assert_eq!(t.poses[0].frame, 2);
        assert_eq!(t.poses[1].frame, 5);
        assert_eq!(t.poses[1].position().x, 1.0);
    }
}
