//! KITTI odometry sequences (left grayscale camera, `image_0`).

use std::path::{Path, PathBuf};

use dkslam_geom::PinholeCamera;

use super::{
    check_given_camera, check_increasing, folder_name, image_size, read_text, require_dir,
    require_file, Dataset, Frame,
};
use crate::trajectory::parse_seconds_to_ns;
use crate::{read_trajectory, DataError, Result, Trajectory, TrajectoryFormat};

/// Folder of the left grayscale images.
const IMAGE_DIR: &str = "image_0";
/// Calibration file.
const CALIB_FILE: &str = "calib.txt";
/// Timestamps file, seconds, one per image.
const TIMES_FILE: &str = "times.txt";
/// Ground truth inside the sequence folder.
const POSES_FILE: &str = "poses.txt";
/// Extension of the image files.
const IMAGE_EXTENSION: &str = "png";

/// A KITTI odometry sequence: `image_0/NNNNNN.png`, `calib.txt` (`P0:`), `times.txt` and
/// optional ground truth (see the [module documentation](crate::dataset)).
#[derive(Clone, Debug)]
pub struct KittiOdometry {
    name: String,
    dir: PathBuf,
    camera: PinholeCamera,
    frames: Vec<Frame>,
    ground_truth: Option<Trajectory>,
    ground_truth_path: Option<PathBuf>,
}

impl KittiOdometry {
    /// Opens a sequence folder and checks it: the images are numbered contiguously from
    /// `000000`, `calib.txt` has a valid `P0:` row (the image size comes from the first image's
    /// header), `times.txt` has one increasing timestamp per image. Ground truth is read from
    /// `poses.txt` in the folder or, for the KITTI layout `<root>/sequences/<seq>`, from
    /// `<root>/poses/<seq>.txt`, whichever exists first; its timestamps are those of `times.txt`.
    ///
    /// # Errors
    /// [`DataError::Missing`] for a missing folder, file or image; [`DataError::Parse`] naming
    /// the file and line for malformed calibration or timestamps; [`DataError::Mismatch`] when
    /// `times.txt` or the ground truth has a different count than `image_0`;
    /// [`DataError::Image`] when the first image's header cannot be read.
    pub fn open(sequence_dir: impl AsRef<Path>) -> Result<Self> {
        Self::open_with_camera(sequence_dir, None)
    }

    /// [`KittiOdometry::open`], with `camera` (when given) instead of `calib.txt`: the folder
    /// then needs no `calib.txt` (one that is there is not read), and the images must have the
    /// camera's size.
    ///
    /// # Errors
    /// Those of [`KittiOdometry::open`]; an invalid camera, and [`DataError::Mismatch`] when
    /// the first image is not of the given camera's size.
    pub fn open_with_camera(
        sequence_dir: impl AsRef<Path>,
        camera: Option<PinholeCamera>,
    ) -> Result<Self> {
        let dir = sequence_dir.as_ref().to_path_buf();
        require_dir(&dir, "KITTI odometry sequence folder")?;
        let image_dir = dir.join(IMAGE_DIR);
        require_dir(
            &image_dir,
            "folder of the left grayscale images 000000.png, 000001.png, ...",
        )?;
        let images = list_images(&image_dir)?;

        let camera = match camera {
            Some(c) => {
                check_given_camera(&c, &images[0])?;
                c
            }
            None => {
                let (width, height) = image_size(&images[0])?;
                let calib = dir.join(CALIB_FILE);
                require_file(&calib, "KITTI calibration with a 'P0:' row")?;
                crate::calib::read_kitti_calib(&calib, width, height)?
            }
        };

        let times_path = dir.join(TIMES_FILE);
        require_file(&times_path, "timestamps in seconds, one line per image")?;
        let times = read_times(&times_path)?;
        if times.len() != images.len() {
            return Err(DataError::Mismatch(format!(
                "{} has {} timestamps but {} has {} images; expected one line per image",
                times_path.display(),
                times.len(),
                image_dir.display(),
                images.len()
            )));
        }

        let frames = images
            .into_iter()
            .zip(times)
            .enumerate()
            .map(|(index, (path, timestamp_ns))| Frame {
                index,
                timestamp_ns,
                path,
            })
            .collect();
        let seq = Self {
            name: format!("kitti/{}", folder_name(&dir)),
            camera,
            frames,
            ground_truth: None,
            ground_truth_path: None,
            dir,
        };
        match seq.default_ground_truth_path() {
            Some(gt) => seq.with_ground_truth(gt),
            None => {
                tracing::debug!(dir = %seq.dir.display(), "KITTI sequence without ground truth");
                Ok(seq)
            }
        }
    }

    /// Uses `path` (KITTI pose format, one 3x4 `world_from_cam` per frame) as ground truth,
    /// with the frames' timestamps attached.
    ///
    /// # Errors
    /// Those of [`read_trajectory`], and [`DataError::Mismatch`] naming both files when the
    /// number of poses differs from the number of images.
    pub fn with_ground_truth(mut self, path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let traj = read_trajectory(path, TrajectoryFormat::Kitti)?;
        if traj.len() != self.frames.len() {
            return Err(DataError::Mismatch(format!(
                "{} has {} poses but {} has {} images; expected one pose per image",
                path.display(),
                traj.len(),
                self.dir.join(IMAGE_DIR).display(),
                self.frames.len()
            )));
        }
        let times: Vec<i64> = self.frames.iter().map(|f| f.timestamp_ns).collect();
        self.ground_truth = Some(traj.with_timestamps(&times)?);
        self.ground_truth_path = Some(path.to_path_buf());
        Ok(self)
    }

    /// The sequence folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The file the ground truth was read from, if any.
    pub fn ground_truth_path(&self) -> Option<&Path> {
        self.ground_truth_path.as_deref()
    }

    /// `poses.txt` in the folder, else `<root>/poses/<seq>.txt` for `<root>/sequences/<seq>`;
    /// the first that exists.
    fn default_ground_truth_path(&self) -> Option<PathBuf> {
        let inside = self.dir.join(POSES_FILE);
        if inside.is_file() {
            return Some(inside);
        }
        let seq = self.dir.file_name()?;
        let sequences = self.dir.parent()?;
        if sequences.file_name()? != "sequences" {
            return None;
        }
        let mut name = seq.to_os_string();
        name.push(".txt");
        let beside = sequences.parent()?.join("poses").join(name);
        beside.is_file().then_some(beside)
    }
}

impl Dataset for KittiOdometry {
    dataset_fields!();

    fn camera(&self) -> &PinholeCamera {
        &self.camera
    }
}

/// The images of `image_0` in frame order; they must be numbered `0..n` without gaps.
fn list_images(image_dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(image_dir).map_err(|e| DataError::io(image_dir, e))?;
    let mut numbered: Vec<(u64, PathBuf)> = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| DataError::io(image_dir, e))?.path();
        let is_png = path
            .extension()
            .is_some_and(|x| x.eq_ignore_ascii_case(IMAGE_EXTENSION));
        let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        // Hidden files (editor and OS droppings) and other extensions are not frames.
        if !is_png || stem.starts_with('.') || !path.is_file() {
            continue;
        }
        let index = stem
            .bytes()
            .all(|b| b.is_ascii_digit())
            .then(|| stem.parse::<u64>().ok())
            .flatten()
            .ok_or_else(|| {
                DataError::parse(
                    &path,
                    0,
                    "image name is not a frame number; expected names such as 000000.png",
                )
            })?;
        numbered.push((index, path));
    }
    if numbered.is_empty() {
        return Err(DataError::Missing {
            path: image_dir.join(format!("{:06}.{IMAGE_EXTENSION}", 0)),
            what: format!(
                "first image; {} holds no .{IMAGE_EXTENSION} images",
                image_dir.display()
            ),
        });
    }
    numbered.sort();
    for pair in numbered.windows(2) {
        if pair[0].0 == pair[1].0 {
            return Err(DataError::Invalid(format!(
                "{} and {} are both frame {}; expected one image per frame number",
                pair[0].1.display(),
                pair[1].1.display(),
                pair[0].0
            )));
        }
    }
    for (expected, (index, _)) in numbered.iter().enumerate() {
        if *index != expected as u64 {
            return Err(DataError::Missing {
                path: image_dir.join(format!("{expected:06}.{IMAGE_EXTENSION}")),
                what: format!(
                    "frame {expected}; {} holds {} images, which must be numbered contiguously from 000000",
                    image_dir.display(),
                    numbered.len()
                ),
            });
        }
    }
    Ok(numbered.into_iter().map(|(_, p)| p).collect())
}

/// `times.txt`: one timestamp in seconds per non-empty line, strictly increasing.
fn read_times(path: &Path) -> Result<Vec<i64>> {
    parse_times(&read_text(path)?, path)
}

/// [`read_times`] of text read from `path`.
pub(crate) fn parse_times(text: &str, path: &Path) -> Result<Vec<i64>> {
    let mut times = Vec::new();
    let mut lines = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() {
            continue;
        }
        let mut fields = line.split_whitespace();
        let (Some(field), None) = (fields.next(), fields.next()) else {
            return Err(DataError::parse(
                path,
                i + 1,
                format!("'{line}': expected a single timestamp in seconds"),
            ));
        };
        let t = parse_seconds_to_ns(field).ok_or_else(|| {
            DataError::parse(
                path,
                i + 1,
                format!("'{field}' is not a timestamp in seconds"),
            )
        })?;
        times.push(t);
        lines.push(i + 1);
    }
    check_increasing(&times, path, |k| lines[k])?;
    Ok(times)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::test_util::{write, write_png};

    const CALIB: &str = "P0: 700 0 8 0 0 710 4 0 0 0 1 0\nP1: 700 0 8 -380 0 710 4 0 0 0 1 0\n";

    fn poses(n: usize) -> String {
        (0..n)
            .map(|i| format!("1 0 0 0 0 1 0 0 0 0 1 {}\n", i as f64 * 0.5))
            .collect()
    }

    /// A sequence of `n` 16x8 frames with calibration and times.
    fn make_sequence(dir: &Path, n: usize) {
        for i in 0..n {
            write_png(&dir.join(format!("image_0/{i:06}.png")), 16, 8, i as u8);
        }
        write(&dir.join("calib.txt"), CALIB);
        let times: String = (0..n).map(|i| format!("{:e}\n", i as f64 * 0.1)).collect();
        write(&dir.join("times.txt"), &times);
    }

    #[test]
    fn opens_a_sequence() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("07");
        make_sequence(&dir, 3);
        write(&dir.join("image_0/notes.txt"), "not an image");
        write(&dir.join("poses.txt"), &poses(3));
        let seq = KittiOdometry::open(&dir).unwrap();
        assert_eq!(seq.name(), "kitti/07");
        assert_eq!(seq.len(), 3);
        assert!(!seq.is_empty());
        let cam = seq.camera();
        assert_eq!(
            (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height),
            (700.0, 710.0, 8.0, 4.0, 16, 8)
        );
        let f = seq.frame(2).unwrap();
        assert_eq!(f.index, 2);
        assert_eq!(f.timestamp_ns, 200_000_000);
        assert_eq!(f.path, dir.join("image_0/000002.png"));
        assert_eq!(f.load_gray().unwrap().get_pixel(0, 0).0[0], 2);
        assert!(seq.frame(3).is_none());
        let all: Vec<Frame> = seq.frames().collect();
        assert_eq!(all.len(), 3);
        assert_eq!(all[1], seq.frame(1).unwrap());
        let gt = seq.ground_truth().unwrap();
        assert_eq!(gt.len(), 3);
        assert_eq!(gt.poses[2].timestamp_ns, Some(200_000_000));
        assert_eq!(gt.poses[2].position().z, 1.0);
        assert_eq!(
            seq.ground_truth_path(),
            Some(dir.join("poses.txt").as_path())
        );
        assert_eq!(seq.dir(), dir.as_path());
    }

    #[test]
    fn finds_ground_truth_of_the_kitti_layout() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("sequences/04");
        make_sequence(&dir, 2);
        let seq = KittiOdometry::open(&dir).unwrap();
        assert!(seq.ground_truth().is_none());
        write(&tmp.path().join("poses/04.txt"), &poses(2));
        let seq = KittiOdometry::open(&dir).unwrap();
        assert_eq!(seq.ground_truth().unwrap().len(), 2);
        assert_eq!(
            seq.ground_truth_path(),
            Some(tmp.path().join("poses/04.txt").as_path())
        );
    }

    #[test]
    fn ground_truth_count_must_match() {
        let tmp = tempfile::tempdir().unwrap();
        make_sequence(tmp.path(), 3);
        let seq = KittiOdometry::open(tmp.path()).unwrap();
        let gt = tmp.path().join("other.txt");
        write(&gt, &poses(2));
        let e = seq.clone().with_ground_truth(&gt).unwrap_err().to_string();
        assert!(
            e.contains("other.txt has 2 poses") && e.contains("image_0 has 3 images"),
            "{e}"
        );
        write(&gt, &format!("{}1 0 0\n", poses(2)));
        let e = seq.with_ground_truth(&gt).unwrap_err().to_string();
        assert!(e.contains("other.txt:3:"), "{e}");
    }

    #[test]
    fn missing_files_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let e = KittiOdometry::open(tmp.path().join("nope")).unwrap_err();
        assert!(
            matches!(e, DataError::Missing { .. }) && e.to_string().contains("nope"),
            "{e}"
        );
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("image_0: missing"), "{e}");
        std::fs::create_dir(tmp.path().join("image_0")).unwrap();
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(
            e.contains("000000.png: missing") && e.contains("holds no .png"),
            "{e}"
        );

        make_sequence(tmp.path(), 2);
        std::fs::remove_file(tmp.path().join("calib.txt")).unwrap();
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("calib.txt: missing (KITTI calibration"), "{e}");
        write(&tmp.path().join("calib.txt"), "P1: 1 2 3\n");
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("calib.txt:0: no 'P0:' row"), "{e}");
        write(&tmp.path().join("calib.txt"), CALIB);
        std::fs::remove_file(tmp.path().join("times.txt")).unwrap();
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("times.txt: missing"), "{e}");
    }

    #[test]
    fn times_must_match_the_images() {
        let tmp = tempfile::tempdir().unwrap();
        make_sequence(tmp.path(), 3);
        write(&tmp.path().join("times.txt"), "0\n0.1\n");
        let e = KittiOdometry::open(tmp.path()).unwrap_err();
        assert!(matches!(e, DataError::Mismatch(_)));
        let e = e.to_string();
        assert!(
            e.contains("times.txt has 2 timestamps") && e.contains("image_0 has 3 images"),
            "{e}"
        );
        write(&tmp.path().join("times.txt"), "0\n\n0.1x\n0.2\n");
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("times.txt:3: '0.1x' is not a timestamp"), "{e}");
        write(&tmp.path().join("times.txt"), "0\n0.1 0.2\n0.2\n");
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(
            e.contains("times.txt:2: '0.1 0.2': expected a single timestamp"),
            "{e}"
        );
        write(&tmp.path().join("times.txt"), "0\n0.2\n0.1\n");
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(
            e.contains("times.txt:3: timestamp") && e.contains("increasing"),
            "{e}"
        );
    }

    #[test]
    fn images_must_be_contiguous_and_readable() {
        let tmp = tempfile::tempdir().unwrap();
        make_sequence(tmp.path(), 3);
        std::fs::remove_file(tmp.path().join("image_0/000001.png")).unwrap();
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(
            e.contains("000001.png: missing (frame 1;") && e.contains("holds 2 images"),
            "{e}"
        );
        write_png(&tmp.path().join("image_0/1.png"), 16, 8, 0);
        write_png(&tmp.path().join("image_0/000001.png"), 16, 8, 0);
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("are both frame 1"), "{e}");
        std::fs::remove_file(tmp.path().join("image_0/1.png")).unwrap();
        write_png(&tmp.path().join("image_0/left_0003.png"), 16, 8, 0);
        let e = KittiOdometry::open(tmp.path()).unwrap_err().to_string();
        assert!(
            e.contains("left_0003.png:0: image name is not a frame number"),
            "{e}"
        );
        std::fs::remove_file(tmp.path().join("image_0/left_0003.png")).unwrap();
        write(
            &tmp.path().join("image_0/000000.png"),
            "this is not a PNG file at all",
        );
        let e = KittiOdometry::open(tmp.path()).unwrap_err();
        assert!(matches!(e, DataError::Image { .. }), "{e}");
        assert!(
            e.to_string().contains("000000.png: cannot decode image"),
            "{e}"
        );
    }
}
