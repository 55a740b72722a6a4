//! TUM RGB-D sequences (the colour images, read as grayscale).

use std::path::{Path, PathBuf};

use dkslam_geom::{Distortion, PinholeCamera};

use super::{
    check_image_size, entry_lines, folder_name, read_text, require_dir, require_file, two_fields,
    Dataset, Frame, FrameList,
};
use crate::trajectory::parse_seconds_to_ns;
use crate::{read_trajectory, DataError, Result, Trajectory, TrajectoryFormat};

/// Image index, `timestamp filename`.
const RGB_LIST: &str = "rgb.txt";
/// Ground truth, TUM format.
const GROUND_TRUTH: &str = "groundtruth.txt";
/// Image size of all TUM RGB-D sequences.
const TUM_WIDTH: u32 = 640;
/// Image size of all TUM RGB-D sequences.
const TUM_HEIGHT: u32 = 480;

/// A TUM RGB-D sequence (see the [module documentation](crate::dataset)).
#[derive(Clone, Debug)]
pub struct TumRgbd {
    name: String,
    dir: PathBuf,
    camera: PinholeCamera,
    frames: Vec<Frame>,
    ground_truth: Option<Trajectory>,
}

impl TumRgbd {
    /// Opens a sequence folder: `rgb.txt` and the images it names (which must exist), and
    /// `groundtruth.txt` when present. `camera` defaults to the published calibration of the
    /// sensor the folder name names (`freiburg1`, `freiburg2` or `freiburg3`, see
    /// [`TumRgbd::freiburg_camera`]). The first image must have the camera's size.
    ///
    /// # Errors
    /// [`DataError::Missing`] for a missing folder or `rgb.txt`, or when no camera is given and
    /// the folder name names none; [`DataError::Parse`] naming the file and line for a
    /// malformed `rgb.txt` line, an image it names that does not exist, decreasing timestamps,
    /// or a malformed `groundtruth.txt`; [`DataError::Mismatch`] when the images are not of the
    /// camera's size.
    pub fn open(dir: impl AsRef<Path>, camera: Option<PinholeCamera>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        require_dir(&dir, "TUM RGB-D sequence folder")?;
        let name = folder_name(&dir);
        let camera = match camera {
            Some(c) => {
                c.validate()?;
                c
            }
            None => Self::camera_from_name(&name).ok_or_else(|| DataError::Missing {
                path: dir.clone(),
                what: format!(
                    "a camera: the folder name '{name}' contains none of freiburg1, freiburg2, freiburg3, so the camera must be given to TumRgbd::open"
                ),
            })?,
        };
        let list = dir.join(RGB_LIST);
        require_file(&list, "TUM image list 'timestamp filename'")?;
        let frames = read_rgb_list(&list, &dir)?;
        check_image_size(&camera, &frames[0].path, &list)?;

        let gt_path = dir.join(GROUND_TRUTH);
        let ground_truth = if gt_path.is_file() {
            Some(read_trajectory(&gt_path, TrajectoryFormat::Tum)?)
        } else {
            tracing::debug!(path = %gt_path.display(), "TUM sequence without ground truth");
            None
        };
        Ok(Self {
            name: format!("tum/{name}"),
            dir,
            camera,
            frames,
            ground_truth,
        })
    }

    /// Uses a TUM trajectory file of `world_from_cam` poses as ground truth.
    ///
    /// # Errors
    /// Those of [`read_trajectory`], naming the file and line.
    pub fn with_ground_truth(mut self, path: impl AsRef<Path>) -> Result<Self> {
        self.ground_truth = Some(read_trajectory(path.as_ref(), TrajectoryFormat::Tum)?);
        Ok(self)
    }

    /// The published calibration of the colour camera of TUM's Freiburg sensor 1, 2 or 3
    /// (640x480; OpenCV coefficient order `k1 k2 p1 p2 k3`); `None` for other numbers.
    ///
    /// - freiburg1: 517.3 516.5 318.6 255.3, distortion 0.2624 -0.9531 -0.0054 0.0026 1.1633
    /// - freiburg2: 520.9 521.0 325.1 249.7, distortion 0.2312 -0.7849 -0.0033 -0.0001 0.9172
    /// - freiburg3: 535.4 539.2 320.1 247.6, no distortion (the images are undistorted)
    pub fn freiburg_camera(sensor: u8) -> Option<PinholeCamera> {
        let (fx, fy, cx, cy, distortion) = match sensor {
            1 => (
                517.3,
                516.5,
                318.6,
                255.3,
                Distortion::RadTan {
                    k1: 0.2624,
                    k2: -0.9531,
                    p1: -0.0054,
                    p2: 0.0026,
                    k3: 1.1633,
                },
            ),
            2 => (
                520.9,
                521.0,
                325.1,
                249.7,
                Distortion::RadTan {
                    k1: 0.2312,
                    k2: -0.7849,
                    p1: -0.0033,
                    p2: -0.0001,
                    k3: 0.9172,
                },
            ),
            3 => (535.4, 539.2, 320.1, 247.6, Distortion::None),
            _ => return None,
        };
        Some(PinholeCamera {
            fx,
            fy,
            cx,
            cy,
            width: TUM_WIDTH,
            height: TUM_HEIGHT,
            distortion,
        })
    }

    /// The camera named by a folder name containing `freiburg1`, `freiburg2` or `freiburg3`.
    fn camera_from_name(name: &str) -> Option<PinholeCamera> {
        let name = name.to_ascii_lowercase();
        (1..=3u8)
            .find(|n| name.contains(&format!("freiburg{n}")))
            .and_then(Self::freiburg_camera)
    }

    /// The sequence folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Dataset for TumRgbd {
    dataset_fields!();

    fn camera(&self) -> &PinholeCamera {
        &self.camera
    }
}

/// `rgb.txt`: `timestamp filename` lines (`#` comments), files relative to `dir`, timestamps
/// increasing, at least one frame.
fn read_rgb_list(list: &Path, dir: &Path) -> Result<Vec<Frame>> {
    parse_rgb_list(&read_text(list)?, list, dir)
}

/// [`read_rgb_list`] of text read from `list`.
pub(crate) fn parse_rgb_list(text: &str, list: &Path, dir: &Path) -> Result<Vec<Frame>> {
    let mut frames = FrameList::default();
    for (line_no, line) in entry_lines(text) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (stamp, file) = two_fields(&fields, list, line_no, "columns (timestamp filename)")?;
        let timestamp_ns = parse_seconds_to_ns(stamp).ok_or_else(|| {
            DataError::parse(
                list,
                line_no,
                format!("column 1: '{stamp}' is not a timestamp in seconds"),
            )
        })?;
        frames.push(list, line_no, dir, file, timestamp_ns)?;
    }
    frames.finish(list, "timestamp filename")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::test_util::{write, write_png};

    const STAMPS: [&str; 3] = [
        "1305031102.175304",
        "1305031102.211214",
        "1305031102.243211",
    ];

    /// A sequence folder `name` with three images of `w`x`h`.
    fn make_sequence(root: &Path, name: &str, w: u32, h: u32) -> PathBuf {
        let dir = root.join(name);
        let mut list = String::from(
            "# color images\n# file: 'rgbd_dataset_freiburg1_xyz.bag'\n# timestamp filename\n",
        );
        for (i, t) in STAMPS.iter().enumerate() {
            write_png(&dir.join(format!("rgb/{t}.png")), w, h, 50 + i as u8);
            list.push_str(&format!("{t} rgb/{t}.png\n"));
        }
        write(&dir.join("rgb.txt"), &list);
        dir
    }

    #[test]
    fn opens_a_freiburg_sequence_with_its_camera() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = make_sequence(tmp.path(), "rgbd_dataset_freiburg1_xyz", 640, 480);
        write(
            &dir.join("groundtruth.txt"),
            "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n1305031098.6659 1.3563 0.6305 1.6380 0.6132 0.5962 -0.3311 -0.3986\n",
        );
        let seq = TumRgbd::open(&dir, None).unwrap();
        assert_eq!(seq.name(), "tum/rgbd_dataset_freiburg1_xyz");
        assert_eq!(seq.len(), 3);
        assert_eq!(*seq.camera(), TumRgbd::freiburg_camera(1).unwrap());
        assert_eq!(
            seq.camera().distortion.coefficients(),
            [0.2624, -0.9531, -0.0054, 0.0026, 1.1633]
        );
        let f = seq.frame(1).unwrap();
        assert_eq!(f.timestamp_ns, 1_305_031_102_211_214_000);
        assert_eq!(f.path, dir.join("rgb/1305031102.211214.png"));
        assert_eq!(f.load_gray().unwrap().get_pixel(5, 5).0[0], 51);
        assert_eq!(
            seq.frames().map(|f| f.index).collect::<Vec<_>>(),
            vec![0, 1, 2]
        );
        let gt = seq.ground_truth().unwrap();
        assert_eq!(gt.len(), 1);
        assert_eq!(gt.poses[0].timestamp_ns, Some(1_305_031_098_665_900_000));
        assert_eq!(seq.dir(), dir.as_path());
    }

    #[test]
    fn published_calibrations() {
        let fr2 = TumRgbd::freiburg_camera(2).unwrap();
        assert_eq!(
            (fr2.fx, fr2.fy, fr2.cx, fr2.cy),
            (520.9, 521.0, 325.1, 249.7)
        );
        assert_eq!(
            fr2.distortion.coefficients(),
            [0.2312, -0.7849, -0.0033, -0.0001, 0.9172]
        );
        let fr3 = TumRgbd::freiburg_camera(3).unwrap();
        assert_eq!(
            (fr3.fx, fr3.fy, fr3.cx, fr3.cy),
            (535.4, 539.2, 320.1, 247.6)
        );
        assert_eq!(fr3.distortion, Distortion::None);
        for n in 1..=3 {
            let c = TumRgbd::freiburg_camera(n).unwrap();
            assert_eq!((c.width, c.height), (640, 480));
            c.validate().unwrap();
        }
        assert!(TumRgbd::freiburg_camera(4).is_none());
        assert_eq!(
            TumRgbd::camera_from_name("rgbd_dataset_Freiburg3_long_office"),
            TumRgbd::freiburg_camera(3)
        );
    }

    #[test]
    fn other_folders_need_a_camera() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = make_sequence(tmp.path(), "my_sequence", 8, 6);
        let e = TumRgbd::open(&dir, None).unwrap_err().to_string();
        assert!(
            e.contains("my_sequence: missing (a camera") && e.contains("must be given"),
            "{e}"
        );
        let cam = PinholeCamera::new(10.0, 10.0, 4.0, 3.0, 8, 6, Distortion::None).unwrap();
        let seq = TumRgbd::open(&dir, Some(cam)).unwrap();
        assert_eq!(*seq.camera(), cam);
        assert!(seq.ground_truth().is_none());
        let gt = tmp.path().join("gt.txt");
        write(&gt, "1 0 0 0 0 0 0 1\n");
        assert_eq!(
            seq.with_ground_truth(&gt)
                .unwrap()
                .ground_truth()
                .unwrap()
                .len(),
            1
        );

        let bad = PinholeCamera { fx: -1.0, ..cam };
        assert!(TumRgbd::open(&dir, Some(bad))
            .unwrap_err()
            .to_string()
            .contains("fx = -1"));
        let wrong = PinholeCamera { width: 9, ..cam };
        let e = TumRgbd::open(&dir, Some(wrong)).unwrap_err().to_string();
        assert!(
            e.contains("is 8x6 but the camera") && e.contains("rgb.txt"),
            "{e}"
        );
    }

    #[test]
    fn list_errors_name_file_and_line() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = make_sequence(tmp.path(), "x_freiburg3_y", 640, 480);
        let list = dir.join("rgb.txt");
        let [a, b, _] = STAMPS;
        let cases = [
            (
                format!("# c\n{a} rgb/{a}.png\n{b} rgb/none.png\n"),
                "rgb.txt:3: image 'rgb/none.png' does not exist",
            ),
            (
                format!("# c\n{a} rgb/{a}.png\n{b}\n"),
                "rgb.txt:3: expected 2 columns (timestamp filename), found 1",
            ),
            (
                format!("{a} rgb/{a}.png extra\n"),
                "rgb.txt:1: expected 2 columns (timestamp filename), found 3",
            ),
            (
                format!("t{a} rgb/{a}.png\n"),
                "rgb.txt:1: column 1: 't1305031102.175304' is not a timestamp",
            ),
            (
                format!("{b} rgb/{b}.png\n{a} rgb/{a}.png\n"),
                "rgb.txt:2: timestamp",
            ),
            ("# nothing\n".to_string(), "rgb.txt:0: no frames"),
        ];
        for (text, want) in cases {
            write(&list, &text);
            let e = TumRgbd::open(&dir, None).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        write(&list, &format!("{a} rgb/{a}.png\n"));
        write(&dir.join("groundtruth.txt"), "1 2 3\n");
        let e = TumRgbd::open(&dir, None).unwrap_err().to_string();
        assert!(e.contains("groundtruth.txt:1: expected 8 columns"), "{e}");
        std::fs::remove_file(&list).unwrap();
        let e = TumRgbd::open(&dir, None).unwrap_err().to_string();
        assert!(e.contains("rgb.txt: missing"), "{e}");
        let e = TumRgbd::open(tmp.path().join("none_freiburg1"), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("none_freiburg1: missing (TUM RGB-D sequence folder)"),
            "{e}"
        );
    }
}
