//! Keyframes: a posed image with its keypoints, descriptors, BoW vector and the landmark each
//! keypoint observes.

use dkslam_bow::WordId;
use dkslam_geom::{PinholeCamera, Se3};
use nalgebra::Vector3;

use crate::error::{MapError, Result};
use crate::ids::{KeyframeId, LandmarkId};

/// The 256-bit binary descriptor (ORB, or the sign-binarised learned descriptor), the one
/// type that features, map and BoW share.
pub use dkslam_base::descriptor::Descriptor256;

/// A sparse tf-idf bag-of-words vector: `(word, weight)` sorted by word (as
/// [`dkslam_bow::BowDatabase::bow_vector`] gives it).
pub type BowVector = Vec<(WordId, f32)>;

/// A keypoint as the map keeps it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Position in the undistorted image at pyramid level 0, pixels (pixel centres at integers),
    /// x to the right. Tracking undistorts before it inserts a keyframe, so the map, BA and
    /// triangulation all work on the pinhole model.
    pub x: f32,
    /// Position in the undistorted image at level 0, pixels, y down.
    pub y: f32,
    /// Pyramid level the keypoint was detected on.
    pub level: u8,
    /// Orientation in radians, where the detector gives one (ORB).
    pub angle: Option<f32>,
}

/// The image pyramid the keypoints were detected on.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pyramid {
    /// Scale between consecutive levels (ORB-SLAM: 1.2), > 1.
    pub scale_factor: f32,
    /// Number of levels, >= 1.
    pub levels: u8,
}

impl Default for Pyramid {
    fn default() -> Self {
        Self {
            scale_factor: 1.2,
            levels: 8,
        }
    }
}

impl Pyramid {
    /// `scale_factor^level` as f64.
    pub fn scale(&self, level: u8) -> f64 {
        f64::from(self.scale_factor).powi(i32::from(level))
    }

    /// Checks `scale_factor > 1` (finite) and `levels >= 1`.
    ///
    /// # Errors
    /// [`MapError::InvalidKeyframe`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.scale_factor.is_finite() && self.scale_factor > 1.0) {
            return Err(MapError::InvalidKeyframe {
                field: "pyramid.scale_factor",
                reason: format!("must be finite and > 1, got {}", self.scale_factor),
            });
        }
        if self.levels == 0 {
            return Err(MapError::InvalidKeyframe {
                field: "pyramid.levels",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// What the caller hands to [`crate::Map::add_keyframe`]: everything but the id and the
/// landmark associations, which the map owns.
#[derive(Clone, Debug, PartialEq)]
pub struct NewKeyframe {
    /// Capture time, nanoseconds (as the dataset readers give it).
    pub timestamp_ns: i64,
    /// The camera's pose in the world.
    pub world_from_cam: Se3,
    /// The (undistorted) camera.
    pub camera: PinholeCamera,
    /// The pyramid of the keypoints.
    pub pyramid: Pyramid,
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// One binary descriptor per keypoint.
    pub binary: Vec<Descriptor256>,
    /// Float descriptors, `descriptor_dim` per keypoint, or empty when the extractor has none.
    pub descriptors: Vec<f32>,
    /// Length of one float descriptor (0 when `descriptors` is empty).
    pub descriptor_dim: u16,
    /// The BoW vector, when the keyframe was added to the BoW database.
    pub bow: Option<BowVector>,
    /// The keyframe's image id in the BoW database, when it was added.
    pub bow_image: Option<u32>,
}

impl NewKeyframe {
    /// A keyframe with keypoints and binary descriptors only (no float descriptors, no BoW).
    pub fn new(
        timestamp_ns: i64,
        world_from_cam: Se3,
        camera: PinholeCamera,
        keypoints: Vec<Keypoint>,
        binary: Vec<Descriptor256>,
    ) -> Self {
        Self {
            timestamp_ns,
            world_from_cam,
            camera,
            pyramid: Pyramid::default(),
            keypoints,
            binary,
            descriptors: Vec::new(),
            descriptor_dim: 0,
            bow: None,
            bow_image: None,
        }
    }

    /// Checks lengths and values.
    ///
    /// # Errors
    /// [`MapError::InvalidKeyframe`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(MapError::InvalidKeyframe { field, reason });
        self.pyramid.validate()?;
        if let Err(e) = self.camera.validate() {
            return bad("camera", e.to_string());
        }
        if !(self
            .world_from_cam
            .translation
            .iter()
            .all(|v| v.is_finite())
            && self
                .world_from_cam
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite()))
        {
            return bad("world_from_cam", "is not finite".into());
        }
        let n = self.keypoints.len();
        if u32::try_from(n).is_err() {
            return bad("keypoints", format!("{n} keypoints, at most 2^32 - 1"));
        }
        if self.binary.len() != n {
            return bad(
                "binary",
                format!("{} descriptors for {n} keypoints", self.binary.len()),
            );
        }
        let dim = usize::from(self.descriptor_dim);
        if self.descriptors.len() != n * dim || (dim == 0) != self.descriptors.is_empty() {
            return bad(
                "descriptors",
                format!(
                    "{} floats for {n} keypoints of dimension {dim}",
                    self.descriptors.len()
                ),
            );
        }
        for (i, k) in self.keypoints.iter().enumerate() {
            if !(k.x.is_finite() && k.y.is_finite() && k.angle.is_none_or(f32::is_finite)) {
                return bad("keypoints", format!("keypoint {i} is not finite"));
            }
            if k.level >= self.pyramid.levels {
                return bad(
                    "keypoints",
                    format!(
                        "keypoint {i} on level {} of a {}-level pyramid",
                        k.level, self.pyramid.levels
                    ),
                );
            }
        }
        if let Some(i) = self.descriptors.iter().position(|v| !v.is_finite()) {
            return bad("descriptors", format!("value {i} is not finite"));
        }
        if let Some(bow) = &self.bow {
            if bow.windows(2).any(|w| w[0].0 >= w[1].0) {
                return bad("bow", "words are not strictly increasing".into());
            }
            if bow.iter().any(|w| !w.1.is_finite()) {
                return bad("bow", "a weight is not finite".into());
            }
        }
        Ok(())
    }
}

/// A keyframe in the map.
#[derive(Clone, Debug, PartialEq)]
pub struct Keyframe {
    pub(crate) id: KeyframeId,
    pub(crate) data: NewKeyframe,
    /// The landmark observed by each keypoint (same order as the keypoints).
    pub(crate) landmarks: Vec<Option<LandmarkId>>,
}

impl Keyframe {
    /// Its id.
    pub fn id(&self) -> KeyframeId {
        self.id
    }
    /// Capture time, nanoseconds.
    pub fn timestamp_ns(&self) -> i64 {
        self.data.timestamp_ns
    }
    /// The camera's pose in the world.
    pub fn world_from_cam(&self) -> &Se3 {
        &self.data.world_from_cam
    }
    /// The world's pose in the camera.
    pub fn cam_from_world(&self) -> Se3 {
        self.data.world_from_cam.inverse()
    }
    /// The camera centre in the world.
    pub fn center_in_world(&self) -> Vector3<f64> {
        self.data.world_from_cam.translation
    }
    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.data.camera
    }
    /// The pyramid of its keypoints.
    pub fn pyramid(&self) -> &Pyramid {
        &self.data.pyramid
    }
    /// Its keypoints.
    pub fn keypoints(&self) -> &[Keypoint] {
        &self.data.keypoints
    }
    /// Its binary descriptors (one per keypoint).
    pub fn binary_descriptors(&self) -> &[Descriptor256] {
        &self.data.binary
    }
    /// The float descriptor of keypoint `i`, when the keyframe has float descriptors.
    pub fn descriptor(&self, i: usize) -> Option<&[f32]> {
        let dim = usize::from(self.data.descriptor_dim);
        if dim == 0 {
            return None;
        }
        self.data.descriptors.get(i * dim..(i + 1) * dim)
    }
    /// Length of a float descriptor (0 when there are none).
    pub fn descriptor_dim(&self) -> u16 {
        self.data.descriptor_dim
    }
    /// The BoW vector as it was set (when the keyframe entered the database), when set. The
    /// database reuses the ids of words it purges, so a word of this copy may since name
    /// another word; the database's own vector (`map.bow()` then
    /// [`dkslam_bow::BowDatabase::bow_vector`] of [`Keyframe::bow_image`]) is kept current.
    pub fn bow(&self) -> Option<&[(WordId, f32)]> {
        self.data.bow.as_deref()
    }
    /// Its image id in the BoW database, when set.
    pub fn bow_image(&self) -> Option<u32> {
        self.data.bow_image
    }
    /// The landmark observed by each keypoint.
    pub fn landmarks(&self) -> &[Option<LandmarkId>] {
        &self.landmarks
    }
    /// The landmark observed by keypoint `i`.
    pub fn landmark(&self, i: u32) -> Option<LandmarkId> {
        self.landmarks.get(i as usize).copied().flatten()
    }
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.data.keypoints.len()
    }
    /// Whether it has no keypoints.
    pub fn is_empty(&self) -> bool {
        self.data.keypoints.is_empty()
    }
    /// Number of keypoints that observe a landmark.
    pub fn tracked_landmarks(&self) -> usize {
        self.landmarks.iter().filter(|l| l.is_some()).count()
    }
    /// Everything the keyframe was created with.
    pub fn data(&self) -> &NewKeyframe {
        &self.data
    }

    /// Heap bytes held (capacity-based) plus the struct itself.
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.data.keypoints.capacity() * std::mem::size_of::<Keypoint>()
            + self.data.binary.capacity() * std::mem::size_of::<Descriptor256>()
            + self.data.descriptors.capacity() * std::mem::size_of::<f32>()
            + self
                .data
                .bow
                .as_ref()
                .map_or(0, |b| b.capacity() * std::mem::size_of::<(WordId, f32)>())
            + self.landmarks.capacity() * std::mem::size_of::<Option<LandmarkId>>()
    }
}
