//! The little-endian byte codec of dkslam's binary files (the map file `DKSLMMAP` and the BoW
//! database `DKBOWIDX`), and their two payload checksums. Each format wraps [`Decoder`] in its
//! own reader that turns a short read into its error (naming the file and the byte offset);
//! floats travel as their bits, so a round trip is exact.
//!
//! ```
//! use dkslam_base::codec::{fnv1a, Decoder, Encoder};
//! let mut w = Encoder::default();
//! w.u32(7);
//! w.f64(-0.5);
//! w.len(3);
//! let mut r = Decoder::new(&w.0);
//! assert_eq!(r.u32(), Some(7));
//! assert_eq!(r.f64(), Some(-0.5));
//! assert_eq!(r.u64(), Some(3));
//! assert_eq!(r.u8(), None); // nothing left: a short read, and the position stays
//! assert_eq!(r.pos(), 20);
//! assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
//! ```

/// Bytes written in order, little-endian.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Encoder(pub Vec<u8>);

/// The little-endian integer methods of [`Encoder`] (`write`) and [`Decoder`] (`read`).
macro_rules! le_ints {
    (write: $($t:ident),*) => {$(
        #[doc = concat!("A `", stringify!($t), "`, little-endian.")]
        pub fn $t(&mut self, v: $t) {
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    )*};
    (read: $($t:ident),*) => {$(
        #[doc = concat!("A `", stringify!($t), "`, little-endian.")]
        pub fn $t(&mut self) -> Option<$t> {
            Some($t::from_le_bytes(self.array()?))
        }
    )*};
}

impl Encoder {
    /// One byte.
    pub fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    le_ints!(write: u16, u32, u64, i64);
    /// The bits of `v`.
    pub fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    /// The bits of `v`.
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    /// A length or count, as a `u64`.
    pub fn len(&mut self, n: usize) {
        self.u64(n as u64);
    }
}

/// Reads what an [`Encoder`] wrote. Each read returns `None` when too few bytes are left, and
/// then leaves the position where it was.
#[derive(Clone, Debug)]
pub struct Decoder<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Decoder<'a> {
    /// A decoder at the start of `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }
    /// Bytes read so far.
    pub fn pos(&self) -> usize {
        self.pos
    }
    /// Bytes left.
    pub fn left(&self) -> usize {
        self.bytes.len() - self.pos
    }
    /// The next `n` bytes.
    pub fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if self.left() < n {
            return None;
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Some(s)
    }
    /// The next `N` bytes.
    pub fn array<const N: usize>(&mut self) -> Option<[u8; N]> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Some(a)
    }
    /// One byte.
    pub fn u8(&mut self) -> Option<u8> {
        Some(self.array::<1>()?[0])
    }
    le_ints!(read: u16, u32, u64, i64);
    /// A float from its bits.
    pub fn f32(&mut self) -> Option<f32> {
        Some(f32::from_bits(self.u32()?))
    }
    /// A float from its bits.
    pub fn f64(&mut self) -> Option<f64> {
        Some(f64::from_bits(self.u64()?))
    }
}

/// FNV-1a, 64 bits: the checksum of the BoW database format.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The checksum of the map format: four multiply-rotate lanes over 8-byte words (fast on large
/// maps), the tail bytes, the length, and a final avalanche. It guards against truncation and
/// corruption, not against tampering.
pub fn lanes64(bytes: &[u8]) -> u64 {
    const K: [u64; 4] = [
        0x9E37_79B9_7F4A_7C15,
        0xC2B2_AE3D_27D4_EB4F,
        0x1656_67B1_9E37_79F9,
        0x85EB_CA77_C2B2_AE63,
    ];
    let mut lanes = K;
    let mut chunks = bytes.chunks_exact(32);
    for c in &mut chunks {
        for (j, lane) in lanes.iter_mut().enumerate() {
            let mut w = [0u8; 8];
            w.copy_from_slice(&c[j * 8..j * 8 + 8]);
            *lane = (*lane ^ u64::from_le_bytes(w))
                .wrapping_mul(K[j] | 1)
                .rotate_left(29);
        }
    }
    let mut h =
        lanes[0] ^ lanes[1].rotate_left(7) ^ lanes[2].rotate_left(13) ^ lanes[3].rotate_left(19);
    for &b in chunks.remainder() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    h ^= bytes.len() as u64;
    h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_width_round_trips_and_short_reads_keep_the_position() {
        let mut w = Encoder::default();
        w.u8(0xAB);
        w.u16(0xBEEF);
        w.u32(0xDEAD_BEEF);
        w.u64(u64::MAX - 1);
        w.i64(-42);
        w.f32(f32::MIN_POSITIVE);
        w.f64(f64::NAN);
        assert_eq!(w.0.len(), 1 + 2 + 4 + 8 + 8 + 4 + 8);
        let mut r = Decoder::new(&w.0);
        assert_eq!(r.u8(), Some(0xAB));
        assert_eq!(r.u16(), Some(0xBEEF));
        assert_eq!(r.u32(), Some(0xDEAD_BEEF));
        assert_eq!(r.u64(), Some(u64::MAX - 1));
        assert_eq!(r.i64(), Some(-42));
        assert_eq!(r.f32(), Some(f32::MIN_POSITIVE));
        assert!(r.f64().is_some_and(f64::is_nan));
        assert_eq!(r.left(), 0);
        let mut short = Decoder::new(&w.0[..3]);
        assert_eq!(short.u8(), Some(0xAB));
        assert_eq!(short.u32(), None);
        assert_eq!(short.pos(), 1);
        assert_eq!(short.u16(), Some(0xBEEF));
    }

    #[test]
    fn the_checksums_see_every_byte_and_the_length() {
        let data: Vec<u8> = (0..100u8).collect();
        for sum in [fnv1a as fn(&[u8]) -> u64, lanes64] {
            let base = sum(&data);
            for i in [0, 31, 32, 64, 99] {
                let mut d = data.clone();
                d[i] ^= 1;
                assert_ne!(sum(&d), base, "byte {i}");
            }
            assert_ne!(sum(&data[..99]), base);
        }
        // FNV-1a's published value for "a". (`lanes64` is checked by the map files saved
        // before it moved here, which still load: dkslam-map's tests.)
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
