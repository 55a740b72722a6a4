//! Seedable randomness for the renderer: re-exported from [`dkslam_geom::rng`].

pub use dkslam_geom::rng::*;
