//! EuRoC MAV sequences (camera `cam0`).

use std::path::{Path, PathBuf};

use dkslam_geom::{PinholeCamera, Se3};

use super::{
    check_given_camera, check_image_size, entry_lines, folder_name, read_text, require_dir,
    require_file, two_fields, Dataset, Frame, FrameList,
};
use crate::calib::{read_euroc_sensor_yaml, EurocCameraInfo};
use crate::{read_trajectory, DataError, Result, Trajectory, TrajectoryFormat};

/// The folder that holds the sensors.
const MAV_DIR: &str = "mav0";
/// The camera folder inside `mav0`.
const CAM_DIR: &str = "cam0";
/// Image index, `timestamp [ns],filename`.
const DATA_CSV: &str = "data.csv";
/// Image folder inside `cam0`.
const IMAGE_DIR: &str = "data";
/// Camera description inside `cam0`.
const SENSOR_YAML: &str = "sensor.yaml";
/// Ground-truth body poses inside `mav0`.
const GROUND_TRUTH_CSV: &str = "state_groundtruth_estimate0/data.csv";

/// A EuRoC MAV sequence read through `cam0` (see the [module documentation](crate::dataset)).
#[derive(Clone, Debug)]
pub struct EurocMav {
    name: String,
    mav_dir: PathBuf,
    info: EurocCameraInfo,
    frames: Vec<Frame>,
    ground_truth: Option<Trajectory>,
}

impl EurocMav {
    /// Opens a sequence: `dir` holds `mav0/`, or is the `mav0` folder itself. Reads
    /// `cam0/sensor.yaml` (camera and `T_BS`) and `cam0/data.csv`, checks that every image it
    /// names exists in `cam0/data/` and that the first one has the calibrated size. Ground truth
    /// is read from `state_groundtruth_estimate0/data.csv` when present (body poses, converted
    /// to `world_from_cam = world_from_body * body_from_cam`).
    ///
    /// # Errors
    /// [`DataError::Missing`] for a missing folder or file; [`DataError::Parse`] naming the file
    /// and line for a malformed `data.csv` line, an image it names that does not exist, or
    /// decreasing timestamps; the camera parser's errors (naming `sensor.yaml`, its line and
    /// field); [`DataError::Mismatch`] when the images are not of the calibrated size.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self> {
        Self::open_with_camera(dir, None)
    }

    /// [`EurocMav::open`], with `camera` (when given) instead of the intrinsics of
    /// `cam0/sensor.yaml`: the images must have the camera's size, and `sensor.yaml` is read
    /// only for `T_BS` (the ground truth's body-to-camera transform) when it is there; without
    /// it `T_BS` is the identity, so a ground truth is taken as camera poses.
    ///
    /// # Errors
    /// Those of [`EurocMav::open`] (a `sensor.yaml` that is there must still parse); an invalid
    /// camera, and [`DataError::Mismatch`] when the first image is not of the given camera's
    /// size.
    pub fn open_with_camera(dir: impl AsRef<Path>, camera: Option<PinholeCamera>) -> Result<Self> {
        let dir = dir.as_ref();
        let mav_dir = if dir.join(MAV_DIR).is_dir() {
            dir.join(MAV_DIR)
        } else if dir.join(CAM_DIR).is_dir() {
            dir.to_path_buf()
        } else {
            return Err(DataError::Missing {
                path: dir.join(MAV_DIR),
                what: "EuRoC 'mav0' folder with cam0/ (pass the sequence folder or mav0 itself)"
                    .into(),
            });
        };
        let cam_dir = mav_dir.join(CAM_DIR);
        require_dir(&cam_dir, "EuRoC camera folder")?;
        let yaml = cam_dir.join(SENSOR_YAML);
        let (info, given) = match camera {
            None => {
                require_file(
                    &yaml,
                    "EuRoC camera description (intrinsics, distortion, T_BS)",
                )?;
                (read_euroc_sensor_yaml(&yaml)?, false)
            }
            Some(c) => {
                let file = if yaml.is_file() {
                    Some(read_euroc_sensor_yaml(&yaml)?)
                } else {
                    None
                };
                let info = EurocCameraInfo {
                    camera: c,
                    body_from_cam: file
                        .as_ref()
                        .map_or_else(Se3::identity, |i| i.body_from_cam),
                    rate_hz: file.and_then(|i| i.rate_hz),
                };
                (info, true)
            }
        };

        let csv = cam_dir.join(DATA_CSV);
        require_file(&csv, "EuRoC image index '#timestamp [ns],filename'")?;
        let image_dir = cam_dir.join(IMAGE_DIR);
        require_dir(&image_dir, "EuRoC image folder")?;
        let frames = read_image_index(&csv, &image_dir)?;
        if given {
            check_given_camera(&info.camera, &frames[0].path)?;
        } else {
            check_image_size(&info.camera, &frames[0].path, &yaml)?;
        }

        // The name of the sequence: the folder above mav0 when there is one.
        let name_dir = if mav_dir.file_name().is_some_and(|n| n == MAV_DIR) {
            mav_dir.parent().unwrap_or(&mav_dir)
        } else {
            &mav_dir
        };
        let seq = Self {
            name: format!("euroc/{}", folder_name(name_dir)),
            info,
            frames,
            ground_truth: None,
            mav_dir,
        };
        let gt = seq.mav_dir.join(GROUND_TRUTH_CSV);
        if gt.is_file() {
            seq.with_ground_truth_euroc(&gt)
        } else {
            tracing::debug!(path = %gt.display(), "EuRoC sequence without ground truth");
            Ok(seq)
        }
    }

    /// Uses a EuRoC ground-truth CSV of body (IMU) poses (`timestamp_ns,px,py,pz,qw,qx,qy,qz,...`
    /// of `world_from_body`) as ground truth, converted to `world_from_cam` with `T_BS`.
    ///
    /// # Errors
    /// Those of [`read_trajectory`], naming the file and line.
    pub fn with_ground_truth_euroc(mut self, path: impl AsRef<Path>) -> Result<Self> {
        let mut traj = read_trajectory(path.as_ref(), TrajectoryFormat::Euroc)?;
        let body_from_cam = self.info.body_from_cam.to_matrix();
        for pose in &mut traj.poses {
            // The file holds world_from_body.
            pose.world_from_cam *= body_from_cam;
        }
        self.ground_truth = Some(traj);
        Ok(self)
    }

    /// Uses a TUM trajectory of camera poses (`world_from_cam`, as the file says) as ground
    /// truth, for example the snippet's `cam0_groundtruth_tum.txt`.
    ///
    /// # Errors
    /// Those of [`read_trajectory`], naming the file and line.
    pub fn with_ground_truth_tum(mut self, path: impl AsRef<Path>) -> Result<Self> {
        self.ground_truth = Some(read_trajectory(path.as_ref(), TrajectoryFormat::Tum)?);
        Ok(self)
    }

    /// `T_BS`: maps points from the camera frame into the body (IMU) frame.
    pub fn body_from_cam(&self) -> Se3 {
        self.info.body_from_cam
    }

    /// The camera rate from `sensor.yaml`, if given.
    pub fn rate_hz(&self) -> Option<f64> {
        self.info.rate_hz
    }

    /// The `mav0` folder.
    pub fn mav_dir(&self) -> &Path {
        &self.mav_dir
    }
}

impl Dataset for EurocMav {
    dataset_fields!();

    fn camera(&self) -> &PinholeCamera {
        &self.info.camera
    }
}

/// `cam0/data.csv`: `timestamp_ns,filename` lines (`#` comments, an optional header), every
/// file present in `image_dir`, timestamps increasing, at least one frame.
fn read_image_index(csv: &Path, image_dir: &Path) -> Result<Vec<Frame>> {
    parse_image_index(&read_text(csv)?, csv, image_dir)
}

/// [`read_image_index`] of text read from `csv`.
pub(crate) fn parse_image_index(text: &str, csv: &Path, image_dir: &Path) -> Result<Vec<Frame>> {
    let mut frames = FrameList::default();
    for (line_no, line) in entry_lines(text) {
        // A header without '#' (some tools write one) is skipped if it comes first.
        if frames.is_empty() && line.starts_with(|c: char| c.is_ascii_alphabetic()) {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let (stamp, file) = two_fields(
            &fields,
            csv,
            line_no,
            "comma-separated columns (timestamp [ns],filename)",
        )?;
        let timestamp_ns: i64 = stamp.parse().map_err(|_| {
            DataError::parse(
                csv,
                line_no,
                format!("column 1: '{stamp}' is not an integer timestamp in ns"),
            )
        })?;
        if file.is_empty() {
            return Err(DataError::parse(
                csv,
                line_no,
                "column 2: empty file name; expected an image file in data/",
            ));
        }
        frames.push(csv, line_no, image_dir, file, timestamp_ns)?;
    }
    frames.finish(csv, "timestamp [ns],filename")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::test_util::{write, write_png};
    use dkslam_geom::{Distortion, UnitQuaternion, Vector3};
    use nalgebra::Matrix4;

    const SENSOR_YAML_TEXT: &str = "%YAML:1.0
sensor_type: camera
T_BS:
  cols: 4
  rows: 4
  data: [0.0, -1.0, 0.0, 0.1,
         1.0, 0.0, 0.0, 0.2,
         0.0, 0.0, 1.0, 0.3,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 20
resolution: [12, 6]
camera_model: pinhole
intrinsics: [10.0, 11.0, 6.0, 3.0] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.2, 0.05, 0.001, 0.0002]
";

    const T0: i64 = 1_403_715_273_262_142_976;
    const DT: i64 = 50_000_000;

    /// `root/mav0/cam0/...` with `n` frames of 12x6.
    fn make_sequence(root: &Path, n: usize) {
        let cam = root.join("mav0/cam0");
        write(&cam.join("sensor.yaml"), SENSOR_YAML_TEXT);
        let mut csv = String::from("#timestamp [ns],filename\n");
        for i in 0..n {
            let t = T0 + i as i64 * DT;
            write_png(&cam.join(format!("data/{t}.png")), 12, 6, 10 * i as u8);
            csv.push_str(&format!("{t},{t}.png\r\n"));
        }
        write(&cam.join("data.csv"), &csv);
    }

    #[test]
    fn opens_a_sequence_from_either_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("MH_01_easy");
        make_sequence(&root, 3);
        for dir in [root.clone(), root.join("mav0")] {
            let seq = EurocMav::open(&dir).unwrap();
            assert_eq!(seq.name(), "euroc/MH_01_easy");
            assert_eq!(seq.len(), 3);
            let cam = seq.camera();
            assert_eq!(
                (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height),
                (10.0, 11.0, 6.0, 3.0, 12, 6)
            );
            assert!(matches!(cam.distortion, Distortion::RadTan { k1, .. } if k1 == -0.2));
            assert_eq!(seq.rate_hz(), Some(20.0));
            assert!((seq.body_from_cam().translation - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-15);
            let f = seq.frame(1).unwrap();
            assert_eq!(f.timestamp_ns, T0 + DT);
            assert_eq!(f.path, root.join(format!("mav0/cam0/data/{}.png", T0 + DT)));
            assert_eq!(f.load_gray().unwrap().get_pixel(3, 3).0[0], 10);
            assert_eq!(seq.frames().count(), 3);
            assert!(seq.ground_truth().is_none());
            assert_eq!(seq.mav_dir(), root.join("mav0").as_path());
        }
    }

    #[test]
    fn ground_truth_is_converted_to_the_camera() {
        let tmp = tempfile::tempdir().unwrap();
        make_sequence(tmp.path(), 2);
        // world_from_body: a rotation of 90 degrees about z and a translation.
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let gt = format!(
            "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v\n{T0},1,2,3,{},{},{},{},0\n",
            q.w, q.i, q.j, q.k
        );
        write(
            &tmp.path().join("mav0/state_groundtruth_estimate0/data.csv"),
            &gt,
        );
        let seq = EurocMav::open(tmp.path()).unwrap();
        let traj = seq.ground_truth().unwrap();
        assert_eq!(traj.len(), 1);
        assert_eq!(traj.poses[0].timestamp_ns, Some(T0));
        let mut world_from_body = Matrix4::identity();
        world_from_body
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(q.to_rotation_matrix().matrix());
        world_from_body[(0, 3)] = 1.0;
        world_from_body[(1, 3)] = 2.0;
        world_from_body[(2, 3)] = 3.0;
        let want = world_from_body * seq.body_from_cam().to_matrix();
        assert!((traj.poses[0].world_from_cam - want).norm() < 1e-12);
        // The camera centre: the body position plus the rotated lever arm (0.1, 0.2, 0.3).
        assert!(
            (traj.poses[0].position() - Vector3::new(1.0 - 0.2, 2.0 + 0.1, 3.3)).norm() < 1e-12
        );

        let tum = tmp.path().join("cam_tum.txt");
        write(
            &tum,
            &format!(
                "# c\n{}.262142976 1 2 3 0 0 0 1\n1403715273.312142976 1 2 3 0 0 0 1\n",
                T0 / 1_000_000_000
            ),
        );
        let seq = seq.with_ground_truth_tum(&tum).unwrap();
        let traj = seq.ground_truth().unwrap();
        assert_eq!(traj.len(), 2);
        assert_eq!(traj.poses[0].timestamp_ns, Some(T0));
        assert_eq!(traj.poses[1].position(), Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn csv_errors_name_file_and_line() {
        let tmp = tempfile::tempdir().unwrap();
        make_sequence(tmp.path(), 2);
        let csv = tmp.path().join("mav0/cam0/data.csv");
        let t1 = T0 + DT;
        let cases = [
            (
                format!("#h\n{T0},{T0}.png\n{t1},missing.png\n"),
                "data.csv:3: image 'missing.png' does not exist",
            ),
            (
                format!("#h\n{T0},{T0}.png\n{t1}\n"),
                "data.csv:3: expected 2 comma-separated columns",
            ),
            (
                format!("#h\n{T0},{T0}.png,x\n"),
                "data.csv:2: expected 2 comma-separated columns (timestamp [ns],filename), found 3",
            ),
            (
                format!("#h\n{T0},{T0}.png\n12.5,{t1}.png\n"),
                "data.csv:3: column 1: '12.5' is not an integer",
            ),
            (
                format!("#h\n{T0},\n"),
                "data.csv:2: column 2: empty file name",
            ),
            (
                format!("#h\n{t1},{t1}.png\n\n{T0},{T0}.png\n"),
                "data.csv:4: timestamp",
            ),
            (
                "#timestamp [ns],filename\n".to_string(),
                "data.csv:0: no frames",
            ),
        ];
        for (text, want) in cases {
            write(&csv, &text);
            let e = EurocMav::open(tmp.path()).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
            assert!(e.contains(&csv.display().to_string()), "{e}");
        }
        // A header line without '#' is accepted.
        write(&csv, &format!("timestamp,filename\n{T0},{T0}.png\n"));
        assert_eq!(EurocMav::open(tmp.path()).unwrap().len(), 1);
    }

    #[test]
    fn layout_and_calibration_errors() {
        let tmp = tempfile::tempdir().unwrap();
        let e = EurocMav::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("mav0: missing (EuRoC 'mav0' folder"), "{e}");
        make_sequence(tmp.path(), 2);
        let yaml = tmp.path().join("mav0/cam0/sensor.yaml");
        write(
            &yaml,
            &SENSOR_YAML_TEXT.replace("resolution: [12, 6]", "resolution: [12, 7]"),
        );
        let e = EurocMav::open(tmp.path()).unwrap_err();
        assert!(matches!(e, DataError::Mismatch(_)), "{e}");
        assert!(
            e.to_string().contains("is 12x6 but the camera")
                && e.to_string().contains("sensor.yaml"),
            "{e}"
        );
        write(
            &yaml,
            &SENSOR_YAML_TEXT.replace("camera_model: pinhole", "camera_model: omni"),
        );
        let e = EurocMav::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("sensor.yaml:12: field 'camera_model'"), "{e}");
        std::fs::remove_file(&yaml).unwrap();
        let e = EurocMav::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("sensor.yaml: missing"), "{e}");
        write(&yaml, SENSOR_YAML_TEXT);
        std::fs::remove_file(tmp.path().join("mav0/cam0/data.csv")).unwrap();
        let e = EurocMav::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("data.csv: missing"), "{e}");
        make_sequence(tmp.path(), 2);
        write(
            &tmp.path().join("mav0/state_groundtruth_estimate0/data.csv"),
            "1,2\n",
        );
        let e = EurocMav::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("state_groundtruth_estimate0/data.csv:1:"), "{e}");
    }
}
