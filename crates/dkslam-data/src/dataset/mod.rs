//! Dataset readers: KITTI odometry, EuRoC MAV and TUM RGB-D, behind one [`Dataset`] trait.
//!
//! A reader checks the layout when it is opened (files present, counts consistent, images named
//! by the index files exist, calibration valid) and then hands out [`Frame`]s lazily: a frame
//! is a timestamp and an image path, and [`Frame::load_gray`] decodes the image when asked.
//! Timestamps are integer nanoseconds. Ground-truth poses are `world_from_cam` of the camera
//! that took the images, as [`Trajectory`] values.
//!
//! # Layouts
//!
//! - **KITTI odometry** ([`KittiOdometry`]), a sequence folder such as `sequences/06/`:
//!   `image_0/000000.png, 000001.png, ...` (left grayscale camera, numbered contiguously from 0),
//!   `calib.txt` (the `P0:` row gives `fx, fy, cx, cy`; images are rectified, so no distortion),
//!   `times.txt` (one timestamp in seconds per image). Ground truth, if present: `poses.txt` in
//!   the folder, or `<root>/poses/<seq>.txt` when the folder is `<root>/sequences/<seq>`
//!   (12 numbers of the 3x4 `world_from_cam` per frame).
//! - **EuRoC MAV** ([`EurocMav`]), the folder holding `mav0/` (or `mav0/` itself):
//!   `mav0/cam0/data.csv` (`#timestamp [ns],filename`), `mav0/cam0/data/<filename>`,
//!   `mav0/cam0/sensor.yaml` (pinhole intrinsics, radial-tangential distortion, `T_BS` =
//!   `body_from_cam`). Ground truth, if present: `mav0/state_groundtruth_estimate0/data.csv`
//!   (body poses `world_from_body`, converted to `world_from_cam = world_from_body * T_BS`).
//! - **TUM RGB-D** ([`TumRgbd`]), a sequence folder such as `rgbd_dataset_freiburg1_xyz/`:
//!   `rgb.txt` (`timestamp filename` lines, `#` comments), the images it names (usually
//!   `rgb/<timestamp>.png`), and `groundtruth.txt` (TUM format, `world_from_cam`) if present.
//!   The camera is the published calibration of `freiburg1`/`2`/`3` when the folder name says
//!   which, or must be given.
//!
//! # Example
//!
//! ```
//! use dkslam_data::{Dataset, KittiOdometry};
//!
//! // A two-frame KITTI-style sequence.
//! let dir = tempfile::tempdir().unwrap();
//! std::fs::create_dir(dir.path().join("image_0")).unwrap();
//! for i in 0..2 {
//!     let image = image::GrayImage::from_pixel(16, 8, image::Luma([100]));
//!     image.save(dir.path().join(format!("image_0/{i:06}.png"))).unwrap();
//! }
//! std::fs::write(dir.path().join("calib.txt"), "P0: 700 0 8 0 0 700 4 0 0 0 1 0\n").unwrap();
//! std::fs::write(dir.path().join("times.txt"), "0.0\n0.1\n").unwrap();
//!
//! let seq = KittiOdometry::open(dir.path()).unwrap();
//! assert_eq!(seq.len(), 2);
//! assert_eq!((seq.camera().width, seq.camera().height), (16, 8));
//! for frame in seq.frames() {
//!     let image = frame.load_gray().unwrap();
//!     assert_eq!(image.dimensions(), (16, 8));
//! }
//! assert_eq!(seq.frame(1).unwrap().timestamp_ns, 100_000_000);
//! assert!(seq.ground_truth().is_none());
//! ```

/// The [`Dataset`] methods that read a reader's `name`, `frames` and `ground_truth` fields.
macro_rules! dataset_fields {
    () => {
        fn name(&self) -> &str {
            &self.name
        }

        fn len(&self) -> usize {
            self.frames.len()
        }

        fn frame(&self, i: usize) -> Option<Frame> {
            self.frames.get(i).cloned()
        }

        fn frames(&self) -> Box<dyn Iterator<Item = Frame> + '_> {
            Box::new(self.frames.iter().cloned())
        }

        fn ground_truth(&self) -> Option<&Trajectory> {
            self.ground_truth.as_ref()
        }
    };
}

mod euroc;
mod kitti;
mod tum;

use std::path::{Path, PathBuf};

use dkslam_geom::PinholeCamera;
use image::GrayImage;

use crate::{DataError, Result, Trajectory};

pub use euroc::EurocMav;
pub use kitti::KittiOdometry;
pub use tum::TumRgbd;

/// One image of a sequence.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// 0-based position in the sequence.
    pub index: usize,
    /// Capture time, nanoseconds (the dataset's clock).
    pub timestamp_ns: i64,
    /// The image file.
    pub path: PathBuf,
}

impl Frame {
    /// Decodes the image as 8-bit grayscale; colour images are converted to luma, 16-bit images
    /// are scaled to 8 bits.
    ///
    /// # Errors
    /// [`DataError::Io`] when the file cannot be read and [`DataError::Image`] when it cannot be
    /// decoded, both naming the file.
    pub fn load_gray(&self) -> Result<GrayImage> {
        let reader = image::ImageReader::open(&self.path)
            .and_then(image::ImageReader::with_guessed_format)
            .map_err(|e| DataError::io(&self.path, e))?;
        let decoded = reader.decode().map_err(|e| image_error(&self.path, e))?;
        Ok(decoded.into_luma8())
    }

    /// Capture time in seconds.
    pub fn timestamp_s(&self) -> f64 {
        self.timestamp_ns as f64 * 1e-9
    }
}

/// A monocular image sequence with its camera and, optionally, ground truth.
pub trait Dataset {
    /// A short name such as `kitti/06`.
    fn name(&self) -> &str;

    /// The camera that took the images.
    fn camera(&self) -> &PinholeCamera;

    /// Number of frames.
    fn len(&self) -> usize;

    /// Whether there are no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Frame `i`, or `None` past the end. Does not read the image.
    fn frame(&self, i: usize) -> Option<Frame>;

    /// All frames in order, lazily (no image is read until [`Frame::load_gray`]).
    fn frames(&self) -> Box<dyn Iterator<Item = Frame> + '_> {
        Box::new((0..self.len()).filter_map(move |i| self.frame(i)))
    }

    /// Ground-truth `world_from_cam` poses, when the dataset has them.
    fn ground_truth(&self) -> Option<&Trajectory>;
}

/// Maps an error of the `image` crate to ours, naming the file.
fn image_error(path: &Path, e: image::ImageError) -> DataError {
    match e {
        image::ImageError::IoError(io) => DataError::io(path, io),
        other => DataError::Image {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    }
}

/// Width and height from the image header (the pixels are not decoded).
fn image_size(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).map_err(|e| image_error(path, e))
}

/// Fails with [`DataError::Mismatch`] when the first image's size differs from the camera's.
fn check_image_size(camera: &PinholeCamera, image: &Path, calibration: &Path) -> Result<()> {
    let (w, h) = image_size(image)?;
    if (w, h) != (camera.width, camera.height) {
        return Err(DataError::Mismatch(format!(
            "{} is {w}x{h} but the camera ({}) is {}x{}; expected images of the calibrated size",
            image.display(),
            calibration.display(),
            camera.width,
            camera.height
        )));
    }
    Ok(())
}

/// [`DataError::Mismatch`] unless `image` has the size of `camera`, given by the caller instead
/// of the dataset's calibration; the camera is checked first.
fn check_given_camera(camera: &PinholeCamera, image: &Path) -> Result<()> {
    camera.validate()?;
    let (w, h) = image_size(image)?;
    if (w, h) != (camera.width, camera.height) {
        return Err(DataError::Mismatch(format!(
            "{} is {w}x{h} but the given camera is {}x{}; expected images of the camera's size",
            image.display(),
            camera.width,
            camera.height
        )));
    }
    Ok(())
}

fn require_file(path: &Path, what: &str) -> Result<()> {
    require(path, path.is_file(), what)
}

fn require_dir(path: &Path, what: &str) -> Result<()> {
    require(path, path.is_dir(), what)
}

/// [`DataError::Missing`] naming `path` and `what` unless `present`.
fn require(path: &Path, present: bool, what: &str) -> Result<()> {
    if present {
        Ok(())
    } else {
        Err(DataError::Missing {
            path: path.to_path_buf(),
            what: what.to_string(),
        })
    }
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))
}

/// The last component of a folder's name, resolving `.` and `..` when needed.
fn folder_name(dir: &Path) -> String {
    let from = |p: &Path| p.file_name().and_then(|n| n.to_str()).map(str::to_string);
    from(dir)
        .filter(|n| n != "." && n != "..")
        .or_else(|| dir.canonicalize().ok().as_deref().and_then(from))
        .unwrap_or_else(|| "unnamed".to_string())
}

/// The lines of an image list file that hold an entry, with their 1-based numbers: trimmed,
/// without the empty lines and the `#` comments.
fn entry_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, raw)| (i + 1, raw.trim()))
        .filter(|(_, line)| !line.is_empty() && !line.starts_with('#'))
}

/// The timestamp and file fields of an entry of an image list, which must have exactly two;
/// `columns` describes them for the error message.
///
/// # Errors
/// [`DataError::Parse`] naming the list and line for another number of fields.
fn two_fields<'a>(
    fields: &[&'a str],
    list: &Path,
    line_no: usize,
    columns: &str,
) -> Result<(&'a str, &'a str)> {
    match *fields {
        [stamp, file] => Ok((stamp, file)),
        _ => Err(DataError::parse(
            list,
            line_no,
            format!("expected 2 {columns}, found {}", fields.len()),
        )),
    }
}

/// Frames collected from an image list file (EuRoC `data.csv`, TUM `rgb.txt`), with the line
/// each came from, so that errors can name it.
#[derive(Debug, Default)]
pub(crate) struct FrameList {
    frames: Vec<Frame>,
    lines: Vec<usize>,
}

impl FrameList {
    /// Whether no frame was added yet.
    pub(crate) fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Adds the image `file` (relative to `image_dir`) of line `line_no` of `list`.
    ///
    /// # Errors
    /// [`DataError::Parse`] naming the list and line when the image does not exist.
    pub(crate) fn push(
        &mut self,
        list: &Path,
        line_no: usize,
        image_dir: &Path,
        file: &str,
        timestamp_ns: i64,
    ) -> Result<()> {
        let path = image_dir.join(file);
        if !path.is_file() {
            return Err(DataError::parse(
                list,
                line_no,
                format!(
                    "image '{file}' does not exist (expected {})",
                    path.display()
                ),
            ));
        }
        self.frames.push(Frame {
            index: self.frames.len(),
            timestamp_ns,
            path,
        });
        self.lines.push(line_no);
        Ok(())
    }

    /// The frames, checked to be non-empty and in increasing time order; `expected` describes a
    /// line of the list for the error message.
    ///
    /// # Errors
    /// [`DataError::Parse`] naming the list (and the line of a timestamp out of order).
    pub(crate) fn finish(self, list: &Path, expected: &str) -> Result<Vec<Frame>> {
        if self.frames.is_empty() {
            return Err(DataError::parse(
                list,
                0,
                format!("no frames; expected lines '{expected}'"),
            ));
        }
        let stamps: Vec<i64> = self.frames.iter().map(|f| f.timestamp_ns).collect();
        check_increasing(&stamps, list, |k| self.lines[k])?;
        Ok(self.frames)
    }
}

/// Fails unless timestamps strictly increase; `line_of(i)` gives the line of entry `i`.
fn check_increasing(
    timestamps_ns: &[i64],
    path: &Path,
    line_of: impl Fn(usize) -> usize,
) -> Result<()> {
    for (i, w) in timestamps_ns.windows(2).enumerate() {
        if w[1] <= w[0] {
            return Err(DataError::parse(
                path,
                line_of(i + 1),
                format!(
                    "timestamp {} ns does not follow {} ns of the line before; expected increasing timestamps",
                    w[1], w[0]
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod test_util {
    use std::path::Path;

    /// Writes a small gray PNG, creating the parent folders.
    pub(crate) fn write_png(path: &Path, width: u32, height: u32, value: u8) {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).unwrap();
        }
        image::GrayImage::from_pixel(width, height, image::Luma([value]))
            .save(path)
            .unwrap();
    }

    pub(crate) fn write(path: &Path, text: &str) {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).unwrap();
        }
        std::fs::write(path, text).unwrap();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn load_gray_converts_colour_and_names_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let rgb = dir.path().join("c.png");
        image::RgbImage::from_pixel(4, 3, image::Rgb([200, 200, 200]))
            .save(&rgb)
            .unwrap();
        let frame = Frame {
            index: 0,
            timestamp_ns: 1_500_000_000,
            path: rgb,
        };
        let gray = frame.load_gray().unwrap();
        assert_eq!(gray.dimensions(), (4, 3));
        assert_eq!(gray.get_pixel(1, 1).0[0], 200);
        assert_eq!(frame.timestamp_s(), 1.5);

        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"not a png").unwrap();
        let e = Frame {
            path: bad.clone(),
            ..frame.clone()
        }
        .load_gray()
        .unwrap_err();
        assert!(matches!(e, DataError::Image { .. }), "{e}");
        assert!(e.to_string().contains(&bad.display().to_string()), "{e}");

        let missing = dir.path().join("missing.png");
        let e = Frame {
            path: missing.clone(),
            ..frame
        }
        .load_gray()
        .unwrap_err();
        assert!(matches!(e, DataError::Io(_)), "{e}");
        assert!(e.to_string().contains("missing.png"), "{e}");
    }

    #[test]
    fn folder_name_resolves_dots() {
        assert_eq!(folder_name(Path::new("/a/b/seq_07")), "seq_07");
        assert_ne!(folder_name(Path::new(".")), ".");
    }
}

/// The text parsers of the dataset readers, for the fuzz targets (`crates/dkslam-fuzz`) and
/// their replay tests: each takes the text of one file and never touches the disk except to
/// check that listed images exist.
pub mod fuzzing {
    use std::path::Path;

    use crate::Result;

    /// KITTI `times.txt`: the timestamps (ns).
    ///
    /// # Errors
    /// The reader's errors, naming `path` and the line.
    pub fn kitti_times(text: &str, path: &Path) -> Result<Vec<i64>> {
        super::kitti::parse_times(text, path)
    }

    /// EuRoC `cam0/data.csv`, images looked up in `image_dir`: the frame count.
    ///
    /// # Errors
    /// The reader's errors, naming `csv` and the line.
    pub fn euroc_image_index(text: &str, csv: &Path, image_dir: &Path) -> Result<usize> {
        super::euroc::parse_image_index(text, csv, image_dir).map(|f| f.len())
    }

    /// TUM `rgb.txt`, images looked up in `dir`: the frame count.
    ///
    /// # Errors
    /// The reader's errors, naming `list` and the line.
    pub fn tum_rgb_list(text: &str, list: &Path, dir: &Path) -> Result<usize> {
        super::tum::parse_rgb_list(text, list, dir).map(|f| f.len())
    }
}
