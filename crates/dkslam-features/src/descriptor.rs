//! Descriptors: L2-normalised `f32` vectors and their binary form (bit `i` set where component
//! `i >= 0`, DK-SLAM eq. 5), with a fast Hamming distance.

pub use dkslam_base::descriptor::{BinaryDescriptor, Descriptor256, DescriptorBits};

/// Dimension of the network's float descriptors.
pub const DESCRIPTOR_DIM: usize = 256;

/// L2-normalises `v` in place; a zero vector stays zero.
pub fn l2_normalize(v: &mut [f32]) {
    let squares = v.iter().map(|x| x * x).sum::<f32>();
    divide_by_norm(v, squares);
}

/// Divides `v` by the square root of `squares`, the sum of its squared components (as
/// [`l2_normalize`] forms it); a zero sum leaves `v` as it is.
pub fn divide_by_norm(v: &mut [f32], squares: f32) {
    let n = squares.sqrt();
    if n > 0.0 {
        for x in v {
            *x /= n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalisation() {
        let mut v = vec![3.0, 4.0];
        l2_normalize(&mut v);
        assert!((v[0] - 0.6).abs() < 1e-7 && (v[1] - 0.8).abs() < 1e-7);
        let mut z = vec![0.0; 4];
        l2_normalize(&mut z);
        assert!(z.iter().all(|x| *x == 0.0));
    }
}
