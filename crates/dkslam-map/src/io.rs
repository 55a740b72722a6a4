//! Saving and loading a whole map.
//!
//! Layout (little-endian): the magic `DKSLMMAP`, the format version (u32), flags (u32; bit 0: a
//! BoW database follows), the payload length (u64), the payload, and a 64-bit checksum of the
//! payload. The payload holds, in order: the id counters and the root; every keyframe (id,
//! timestamp, pose bits, camera, pyramid, keypoints, binary and float descriptors, BoW vector,
//! landmark slots, parent); every landmark (id, position, descriptor, normal, distance range,
//! counters, reference and first keyframe, observations); the covisibility edges; the loop
//! edges; the frame records; and the BoW database in its own format. All floats are stored as
//! their bits, so a round trip is exact.
//!
//! Loading parses everything into a new map and runs [`Map::check`] on it before returning: a
//! wrong magic or version, a short or corrupt file, or a map that breaks an invariant is an
//! error naming the file and the byte offset, never a panic or a half-loaded map. Saving writes
//! a temporary sibling, syncs it, and renames it over the target, so a crash leaves either the
//! old map or the new one.

use std::path::Path;

use dkslam_base::codec::{lanes64, Decoder, Encoder as Writer};
use dkslam_base::fs::FormatError;

use dkslam_geom::{Distortion, PinholeCamera, Se3};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use petgraph::graphmap::{DiGraphMap, UnGraphMap};

use crate::error::{MapError, Result};
use crate::ids::{KeyframeId, LandmarkId};
use crate::keyframe::{Keyframe, Keypoint, NewKeyframe, Pyramid};
use crate::landmark::Landmark;
use crate::map::{Map, MapBow};
use crate::trajectory::{FrameRecord, RelativePose};

const MAGIC: &[u8; 8] = b"DKSLMMAP";
/// The format version this build writes and reads.
pub const MAP_FORMAT_VERSION: u32 = 1;
const FLAG_BOW: u32 = 1;
/// Bytes before the payload: magic, version, flags, payload length.
const HEADER_LEN: usize = 8 + 4 + 4 + 8;
/// The "none" id in a keypoint slot or a parent field.
const NONE_ID: u64 = u64::MAX;
/// How far from 1 a stored rotation quaternion's norm may be.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// The payload's checksum ([`dkslam_base::codec::lanes64`]).
pub(crate) fn checksum(bytes: &[u8]) -> u64 {
    lanes64(bytes)
}

/// The map format's writes beyond the codec's numbers.
trait WriteExt {
    fn opt_id(&mut self, id: Option<u64>);
    fn vec3(&mut self, v: &Vector3<f64>);
    fn se3(&mut self, t: &Se3);
}

impl WriteExt for Writer {
    fn opt_id(&mut self, id: Option<u64>) {
        self.u64(id.unwrap_or(NONE_ID));
    }
    fn vec3(&mut self, v: &Vector3<f64>) {
        for x in v.iter() {
            self.f64(*x);
        }
    }
    fn se3(&mut self, t: &Se3) {
        for x in t.rotation.coords.iter() {
            self.f64(*x);
        }
        self.vec3(&t.translation);
    }
}

struct Reader<'a> {
    d: Decoder<'a>,
    base: usize,
    path: &'a Path,
}

/// One method a scalar type: the codec's read of it, or the truncation error naming `what`.
macro_rules! scalar_reads {
    ($($t:ident),*) => {$(
        fn $t(&mut self, what: &str) -> Result<$t> {
            self.read(Decoder::$t, what)
        }
    )*};
}

impl<'a> Reader<'a> {
    fn err(&self, message: impl Into<String>) -> MapError {
        let at = self.base + self.d.pos();
        FormatError::new(self.path, format!("at byte {at}: {}", message.into())).into()
    }
    /// A read of the codec, or the truncation error naming `what`.
    fn read<T>(&mut self, v: impl FnOnce(&mut Decoder<'a>) -> Option<T>, what: &str) -> Result<T> {
        v(&mut self.d).ok_or_else(|| self.err(format!("truncated while reading {what}")))
    }
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        self.read(|d| d.take(n), what)
    }
    scalar_reads!(u8, u16, u32, u64, i64, f32, f64);
    /// Checks that ids come in increasing order: `id` after `last`, which it then becomes.
    fn ascending<T: Ord + Copy + std::fmt::Display>(
        &self,
        last: &mut Option<T>,
        id: T,
    ) -> Result<()> {
        if last.is_some_and(|l| l >= id) {
            return Err(self.err(format!("{id} out of order or repeated")));
        }
        *last = Some(id);
        Ok(())
    }
    fn finite(&mut self, what: &str) -> Result<f64> {
        let v = self.f64(what)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(format!("{what} is not finite")))
        }
    }
    fn flag(&mut self, what: &str) -> Result<bool> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(self.err(format!("{what}: flag {v}, expected 0 or 1"))),
        }
    }
    /// A count of elements of at least `min_size` bytes each, bounded by what is left.
    fn count(&mut self, min_size: usize, what: &str) -> Result<usize> {
        let n = self.u64(what)?;
        let left = self.d.left() as u64;
        if n.saturating_mul(min_size as u64) > left {
            return Err(self.err(format!(
                "{what}: {n} entries cannot fit in the {left} bytes left"
            )));
        }
        Ok(n as usize)
    }
    fn opt_id(&mut self, what: &str) -> Result<Option<u64>> {
        let v = self.u64(what)?;
        Ok((v != NONE_ID).then_some(v))
    }
    fn vec3(&mut self, what: &str) -> Result<Vector3<f64>> {
        Ok(Vector3::new(
            self.finite(what)?,
            self.finite(what)?,
            self.finite(what)?,
        ))
    }
    fn se3(&mut self, what: &str) -> Result<Se3> {
        let q = [
            self.finite(what)?,
            self.finite(what)?,
            self.finite(what)?,
            self.finite(what)?,
        ];
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(self.err(format!("{what}: rotation quaternion has norm {norm}")));
        }
        // Coordinates are (i, j, k, w); kept bit for bit.
        let rotation = UnitQuaternion::new_unchecked(Quaternion::new(q[3], q[0], q[1], q[2]));
        Ok(Se3::new(rotation, self.vec3(what)?))
    }
}

impl Map {
    /// The map in the saved format, version [`MAP_FORMAT_VERSION`] (little-endian): the magic
    /// `DKSLMMAP`, the version (u32), flags (u32; bit 0: a BoW database follows), the payload
    /// length (u64), the payload, and a 64-bit checksum of the payload. The payload holds the
    /// id counters and root, every keyframe (pose, camera, pyramid, keypoints, descriptors, BoW
    /// vector, landmark slots, parent), every landmark, the covisibility and loop edges, the
    /// frame records and the BoW database in its own format; floats are stored as bits.
    pub fn to_bytes(&self) -> Vec<u8> {
        let keypoints: usize = self.keyframes.values().map(|k| k.len()).sum();
        let mut w = Writer(Vec::with_capacity(
            1024 + keypoints * 64 + self.landmarks.len() * 160,
        ));
        w.u64(self.next_keyframe);
        w.u64(self.next_landmark);
        w.opt_id(self.root.map(|r| r.0));
        w.len(self.keyframes.len());
        for kf in self.keyframes.values() {
            let d = &kf.data;
            w.u64(kf.id.0);
            w.i64(d.timestamp_ns);
            w.se3(&d.world_from_cam);
            let c = &d.camera;
            for v in [c.fx, c.fy, c.cx, c.cy] {
                w.f64(v);
            }
            w.u32(c.width);
            w.u32(c.height);
            match c.distortion {
                Distortion::None => w.u8(0),
                Distortion::RadTan { .. } => {
                    w.u8(1);
                    for v in c.distortion.coefficients() {
                        w.f64(v);
                    }
                }
            }
            w.f32(d.pyramid.scale_factor);
            w.u8(d.pyramid.levels);
            w.len(d.keypoints.len());
            for k in &d.keypoints {
                w.f32(k.x);
                w.f32(k.y);
                w.u8(k.level);
                match k.angle {
                    Some(a) => {
                        w.u8(1);
                        w.f32(a);
                    }
                    None => w.u8(0),
                }
            }
            for b in &d.binary {
                for x in b {
                    w.u64(*x);
                }
            }
            w.u16(d.descriptor_dim);
            w.len(d.descriptors.len());
            for x in &d.descriptors {
                w.f32(*x);
            }
            match &d.bow {
                Some(bow) => {
                    w.u8(1);
                    w.len(bow.len());
                    for &(word, weight) in bow {
                        w.u32(word);
                        w.f32(weight);
                    }
                }
                None => w.u8(0),
            }
            match d.bow_image {
                Some(i) => {
                    w.u8(1);
                    w.u32(i);
                }
                None => w.u8(0),
            }
            for l in &kf.landmarks {
                w.opt_id(l.map(|l| l.0));
            }
            w.opt_id(self.parent(kf.id).ok().flatten().map(|p| p.0));
        }
        w.len(self.landmarks.len());
        for lm in self.landmarks.values() {
            w.u64(lm.id.0);
            w.vec3(&lm.point_in_world);
            for x in &lm.descriptor {
                w.u64(*x);
            }
            w.vec3(&lm.normal);
            w.f64(lm.min_distance);
            w.f64(lm.max_distance);
            w.u32(lm.visible);
            w.u32(lm.found);
            w.u64(lm.reference.0);
            w.u64(lm.first_keyframe.0);
            w.len(lm.observations.len());
            for &(k, i) in &lm.observations {
                w.u64(k.0);
                w.u32(i);
            }
        }
        let covis = self.all_covisibility_edges();
        w.len(covis.len());
        for (a, b, weight) in covis {
            w.u64(a.0);
            w.u64(b.0);
            w.u32(weight);
        }
        let loops = self.all_loop_edges();
        w.len(loops.len());
        for (a, b) in loops {
            w.u64(a.0);
            w.u64(b.0);
        }
        w.len(self.frames.len());
        for f in &self.frames {
            w.i64(f.timestamp_ns);
            match &f.pose {
                Some(p) => {
                    w.u8(1);
                    w.u64(p.reference.0);
                    w.se3(&p.reference_from_cam);
                }
                None => w.u8(0),
            }
        }
        if let Some(bow) = &self.bow {
            let bytes = bow.to_bytes();
            w.len(bytes.len());
            w.0.extend_from_slice(&bytes);
        }
        wrap_payload(&w.0, self.bow.is_some())
    }

    /// Reads a map from bytes in the saved format; `path` names the source in errors.
    ///
    /// # Errors
    /// [`MapError::Format`] for a wrong magic, version or checksum, a truncated or corrupt
    /// payload, or a map that breaks an invariant; [`MapError::Bow`] for a bad BoW database.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let fmt = |message: String| MapError::from(FormatError::new(path, message));
        if bytes.len() < HEADER_LEN + 8 {
            return Err(fmt(format!(
                "{} bytes: too short for a dkslam map (header and checksum are {} bytes)",
                bytes.len(),
                HEADER_LEN + 8
            )));
        }
        if &bytes[..8] != MAGIC {
            return Err(fmt("not a dkslam map (wrong magic)".into()));
        }
        let mut r = Reader {
            d: Decoder::new(&bytes[8..]),
            base: 8,
            path,
        };
        let version = r.u32("version")?;
        if version != MAP_FORMAT_VERSION {
            return Err(fmt(format!(
                "format version {version}, this build reads version {MAP_FORMAT_VERSION}"
            )));
        }
        let flags = r.u32("flags")?;
        if flags & !FLAG_BOW != 0 {
            return Err(fmt(format!("unknown flags {flags:#x}")));
        }
        let len = r.u64("payload length")?;
        let expected = (bytes.len() - HEADER_LEN - 8) as u64;
        if len != expected {
            return Err(fmt(format!(
                "payload length {len}, but the file holds {expected} bytes of payload (truncated or extended)"
            )));
        }
        let payload = &bytes[HEADER_LEN..bytes.len() - 8];
        let mut sum = [0u8; 8];
        sum.copy_from_slice(&bytes[bytes.len() - 8..]);
        if u64::from_le_bytes(sum) != checksum(payload) {
            return Err(fmt("checksum mismatch (the file is corrupt)".into()));
        }
        let map = parse_payload(payload, flags & FLAG_BOW != 0, path)?;
        map.check()
            .map_err(|e| fmt(format!("inconsistent map: {}", e.0)))?;
        Ok(map)
    }

    /// Saves to `path`: a temporary sibling is written and synced, then renamed over `path`, so
    /// a failed or interrupted save leaves the previous file intact.
    ///
    /// # Errors
    /// [`MapError::Io`].
    pub fn save(&self, path: &Path) -> Result<()> {
        write_atomically(path, &self.to_bytes())
    }

    /// Loads a map saved by [`Map::save`].
    ///
    /// # Errors
    /// [`MapError::Io`], or as [`Map::from_bytes`].
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = dkslam_base::fs::read(path)?;
        Self::from_bytes(&bytes, path)
    }
}

fn wrap_payload(payload: &[u8], has_bow: bool) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len() + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&MAP_FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(if has_bow { FLAG_BOW } else { 0 }).to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&checksum(payload).to_le_bytes());
    out
}

/// Writes `bytes` to a temporary sibling of `path`, syncs it, renames it over `path` and syncs
/// the directory.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(dkslam_base::fs::write_atomic(path, bytes)?)
}

fn parse_payload(payload: &[u8], has_bow: bool, path: &Path) -> Result<Map> {
    let mut r = Reader {
        d: Decoder::new(payload),
        base: HEADER_LEN,
        path,
    };
    let mut map = Map::new();
    map.next_keyframe = r.u64("next keyframe id")?;
    map.next_landmark = r.u64("next landmark id")?;
    map.root = r.opt_id("root")?.map(KeyframeId);
    // Keyframes.
    let n_kf = r.count(8, "keyframe count")?;
    let mut parents = Vec::with_capacity(n_kf);
    let mut last: Option<KeyframeId> = None;
    for _ in 0..n_kf {
        let id = KeyframeId(r.u64("keyframe id")?);
        r.ascending(&mut last, id)?;
        let timestamp_ns = r.i64("timestamp")?;
        let world_from_cam = r.se3("keyframe pose")?;
        let (fx, fy, cx, cy) = (r.f64("fx")?, r.f64("fy")?, r.f64("cx")?, r.f64("cy")?);
        let (width, height) = (r.u32("width")?, r.u32("height")?);
        let distortion = match r.u8("distortion model")? {
            0 => Distortion::None,
            1 => Distortion::RadTan {
                k1: r.f64("k1")?,
                k2: r.f64("k2")?,
                p1: r.f64("p1")?,
                p2: r.f64("p2")?,
                k3: r.f64("k3")?,
            },
            v => return Err(r.err(format!("{id}: distortion model {v}, expected 0 or 1"))),
        };
        let camera = PinholeCamera::new(fx, fy, cx, cy, width, height, distortion)
            .map_err(|e| r.err(format!("{id}: {e}")))?;
        let pyramid = Pyramid {
            scale_factor: r.f32("pyramid scale")?,
            levels: r.u8("pyramid levels")?,
        };
        // A keypoint takes at least 10 bytes, its descriptor 32 and its slot 8.
        let n = r.count(50, "keypoint count")?;
        let mut keypoints = Vec::with_capacity(n);
        for _ in 0..n {
            let x = r.f32("keypoint x")?;
            let y = r.f32("keypoint y")?;
            let level = r.u8("keypoint level")?;
            let angle = if r.flag("keypoint angle flag")? {
                Some(r.f32("keypoint angle")?)
            } else {
                None
            };
            keypoints.push(Keypoint { x, y, level, angle });
        }
        let mut binary = Vec::with_capacity(n);
        for _ in 0..n {
            binary.push([
                r.u64("descriptor")?,
                r.u64("descriptor")?,
                r.u64("descriptor")?,
                r.u64("descriptor")?,
            ]);
        }
        let descriptor_dim = r.u16("descriptor dimension")?;
        let n_desc = r.count(4, "float descriptor length")?;
        let mut descriptors = Vec::with_capacity(n_desc);
        for _ in 0..n_desc {
            descriptors.push(r.f32("float descriptor")?);
        }
        let bow = if r.flag("BoW vector flag")? {
            let m = r.count(8, "BoW vector length")?;
            let mut v = Vec::with_capacity(m);
            for _ in 0..m {
                v.push((r.u32("BoW word")?, r.f32("BoW weight")?));
            }
            Some(v)
        } else {
            None
        };
        let bow_image = if r.flag("BoW image flag")? {
            Some(r.u32("BoW image")?)
        } else {
            None
        };
        let mut landmarks = Vec::with_capacity(n);
        for _ in 0..n {
            landmarks.push(r.opt_id("landmark slot")?.map(LandmarkId));
        }
        parents.push((id, r.opt_id("parent")?.map(KeyframeId)));
        let data = NewKeyframe {
            timestamp_ns,
            world_from_cam,
            camera,
            pyramid,
            keypoints,
            binary,
            descriptors,
            descriptor_dim,
            bow,
            bow_image,
        };
        data.validate().map_err(|e| r.err(format!("{id}: {e}")))?;
        if let Some(image) = bow_image {
            if map.bow_images.insert(image, id).is_some() {
                return Err(r.err(format!("{id}: BoW image {image} used twice")));
            }
        }
        map.keyframes.insert(
            id,
            Keyframe {
                id,
                data,
                landmarks,
            },
        );
    }
    // Landmarks.
    let n_lm = r.count(8, "landmark count")?;
    let mut last: Option<LandmarkId> = None;
    for _ in 0..n_lm {
        let id = LandmarkId(r.u64("landmark id")?);
        r.ascending(&mut last, id)?;
        let point_in_world = r.vec3("landmark position")?;
        let descriptor = [
            r.u64("landmark descriptor")?,
            r.u64("landmark descriptor")?,
            r.u64("landmark descriptor")?,
            r.u64("landmark descriptor")?,
        ];
        let normal = r.vec3("landmark normal")?;
        let min_distance = r.finite("landmark min distance")?;
        let max_distance = r.finite("landmark max distance")?;
        let visible = r.u32("visible counter")?;
        let found = r.u32("found counter")?;
        let reference = KeyframeId(r.u64("reference keyframe")?);
        let first_keyframe = KeyframeId(r.u64("first keyframe")?);
        let m = r.count(12, "observation count")?;
        let mut observations = Vec::with_capacity(m);
        for _ in 0..m {
            observations.push((
                KeyframeId(r.u64("observation keyframe")?),
                r.u32("observation keypoint")?,
            ));
        }
        map.landmarks.insert(
            id,
            Box::new(Landmark {
                id,
                point_in_world,
                observations,
                descriptor,
                normal,
                min_distance,
                max_distance,
                visible,
                found,
                reference,
                first_keyframe,
            }),
        );
    }
    // Graphs.
    let mut covisibility = UnGraphMap::with_capacity(map.keyframes.len(), 0);
    let mut tree = DiGraphMap::with_capacity(map.keyframes.len(), map.keyframes.len());
    let mut loops = UnGraphMap::with_capacity(map.keyframes.len(), 0);
    for &k in map.keyframes.keys() {
        covisibility.add_node(k);
        tree.add_node(k);
        loops.add_node(k);
    }
    for (child, parent) in parents {
        if let Some(p) = parent {
            if !map.keyframes.contains_key(&p) || p == child {
                return Err(r.err(format!("{child}: parent {} is not a keyframe", p.0)));
            }
            tree.add_edge(p, child, ());
        }
    }
    let n_cov = r.count(20, "covisibility edge count")?;
    for _ in 0..n_cov {
        let a = KeyframeId(r.u64("covisibility edge")?);
        let b = KeyframeId(r.u64("covisibility edge")?);
        let w = r.u32("covisibility weight")?;
        if a >= b || !map.keyframes.contains_key(&a) || !map.keyframes.contains_key(&b) {
            return Err(r.err(format!(
                "covisibility edge ({}, {}) is not between two keyframes",
                a.0, b.0
            )));
        }
        if covisibility.add_edge(a, b, w).is_some() {
            return Err(r.err(format!("covisibility edge ({}, {}) repeated", a.0, b.0)));
        }
    }
    let n_loop = r.count(16, "loop edge count")?;
    for _ in 0..n_loop {
        let a = KeyframeId(r.u64("loop edge")?);
        let b = KeyframeId(r.u64("loop edge")?);
        if a >= b || !map.keyframes.contains_key(&a) || !map.keyframes.contains_key(&b) {
            return Err(r.err(format!(
                "loop edge ({}, {}) is not between two keyframes",
                a.0, b.0
            )));
        }
        loops.add_edge(a, b, ());
    }
    map.covisibility = covisibility;
    map.tree = tree;
    map.loops = loops;
    // Frames.
    let n_frames = r.count(9, "frame count")?;
    map.frames.reserve_exact(n_frames);
    for _ in 0..n_frames {
        let timestamp_ns = r.i64("frame timestamp")?;
        let pose = if r.flag("frame tracked flag")? {
            Some(RelativePose {
                reference: KeyframeId(r.u64("frame reference")?),
                reference_from_cam: r.se3("frame pose")?,
            })
        } else {
            None
        };
        map.frames.push(FrameRecord { timestamp_ns, pose });
    }
    if has_bow {
        let n = r.count(1, "BoW database length")?;
        let bytes = r.take(n, "BoW database")?;
        map.bow = Some(MapBow::from_bytes(bytes, path)?);
    }
    if r.d.pos() != payload.len() {
        return Err(r.err(format!(
            "{} bytes after the end of the map",
            payload.len() - r.d.pos()
        )));
    }
    Ok(map)
}

/// Helpers for the fuzz target: wrap arbitrary payload bytes in a valid header and checksum so
/// the fuzzer reaches the parser instead of stopping at the checksum.
#[doc(hidden)]
pub mod fuzzing {
    /// `payload` with the magic, version, flags (`has_bow`), length and checksum around it.
    pub fn wrap(payload: &[u8], has_bow: bool) -> Vec<u8> {
        super::wrap_payload(payload, has_bow)
    }

    /// The payload of a saved map (the bytes between the header and the checksum), or `None`
    /// when `bytes` is too short.
    pub fn payload(bytes: &[u8]) -> Option<&[u8]> {
        bytes.get(super::HEADER_LEN..bytes.len().checked_sub(8)?)
    }
}
