//! Loop-closing configuration: every threshold with its documented default
//! ([`LoopConfig::default`]), read from TOML with unknown fields refused.

use serde::{Deserialize, Serialize};

use crate::error::{LoopError, Result};

/// The configuration format version this build reads.
pub const LOOP_CONFIG_VERSION: u32 = 1;

/// Everything the loop closer reads.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Format version; must be [`LOOP_CONFIG_VERSION`].
    pub version: u32,
    /// Seed of the Sim(3) RANSAC.
    pub seed: u64,
    /// Loop closing on (default true); false keeps only the BoW database (the ablation).
    pub enabled: bool,
    /// Keyframes sharing at least this many landmarks with the current one are its neighbours
    /// (default 15, ORB-SLAM's connection threshold): they are not loop candidates, and the
    /// correction moves them with the current keyframe. Weaker links (a few landmarks that the
    /// tracker re-found across a drifted revisit) do not hide a loop.
    pub min_neighbour_weight: u32,
    /// Candidates of the BoW island tried per keyframe, best score first (default 3).
    pub max_candidates: usize,
    /// Brute-force Hamming matches fed to GMS: at most this many bits (default 100 of 256,
    /// ORB-SLAM's `TH_HIGH`), mutual nearest neighbours, no ratio test (GMS does the filtering).
    pub match_max_distance: u32,
    /// GMS grid cells per image side (default 20, as the GMS paper).
    pub gms_grid: usize,
    /// GMS threshold factor alpha (default 6).
    pub gms_alpha: f32,
    /// GMS inliers a candidate needs (the paper: 20).
    pub min_gms_inliers: usize,
    /// GMS inliers with a landmark on both sides needed to try a Sim(3) (default 20).
    pub min_landmark_matches: usize,
    /// Sim(3) RANSAC iterations (default 300, ORB-SLAM's `Sim3Solver`).
    pub ransac_iterations: usize,
    /// Chi-square threshold of a RANSAC inlier, each image (default 9.21, 2 DoF 99 %), scaled
    /// by the keypoint's level variance.
    pub ransac_chi2: f64,
    /// A RANSAC (and final) inlier's two 3D points may differ by at most this fraction of its
    /// depth after the similarity (default 0.2): reprojection alone cannot tell the scale when
    /// the two camera centres are close.
    pub max_relative_3d_error: f64,
    /// RANSAC inliers needed (default 20).
    pub min_ransac_inliers: usize,
    /// Radius of the Sim(3)-guided matching at level 0, pixels, scaled by the level
    /// (default 7.5, ORB-SLAM's `SearchBySim3`).
    pub guided_radius_px: f32,
    /// Hamming threshold of guided and projection matching (default 100).
    pub guided_max_distance: u32,
    /// Inliers after the Sim(3) optimisation needed (default 20, ORB-SLAM).
    pub min_sim3_inliers: usize,
    /// Radius of the final projection of the loop neighbourhood into the current keyframe
    /// (default 10 px at level 0, ORB-SLAM).
    pub projection_radius_px: f32,
    /// Matched landmarks after that projection needed to accept the loop (default 40, ORB-SLAM).
    pub min_total_matches: usize,
    /// Keyframes of the loop neighbourhood (the loop keyframe and its best covisible ones,
    /// default 10).
    pub loop_neighbours: usize,
    /// Radius of the fusion of the loop landmarks into the corrected keyframes (default 4 px at
    /// level 0, ORB-SLAM's loop `SearchAndFuse`).
    pub fuse_radius_px: f32,
    /// Hamming threshold of that fusion (default 50).
    pub fuse_max_distance: u32,
    /// Covisibility weight of the essential graph's covisibility edges (default 100, ORB-SLAM).
    pub essential_min_weight: u32,
    /// Levenberg-Marquardt iterations of the essential graph (default 20, ORB-SLAM).
    pub essential_iterations: usize,
    /// Run a global BA after the essential graph (default true).
    pub global_ba: bool,
    /// Its iterations (default 10, ORB-SLAM).
    pub global_ba_iterations: usize,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            version: LOOP_CONFIG_VERSION,
            seed: 1,
            enabled: true,
            min_neighbour_weight: 15,
            max_candidates: 3,
            match_max_distance: 100,
            gms_grid: 20,
            gms_alpha: 6.0,
            min_gms_inliers: 20,
            min_landmark_matches: 20,
            ransac_iterations: 300,
            ransac_chi2: 9.21,
            max_relative_3d_error: 0.2,
            min_ransac_inliers: 20,
            guided_radius_px: 7.5,
            guided_max_distance: 100,
            min_sim3_inliers: 20,
            projection_radius_px: 10.0,
            min_total_matches: 40,
            loop_neighbours: 10,
            fuse_radius_px: 4.0,
            fuse_max_distance: 50,
            essential_min_weight: 100,
            essential_iterations: 20,
            global_ba: true,
            global_ba_iterations: 10,
        }
    }
}

fn bad(field: &'static str, reason: impl Into<String>) -> LoopError {
    LoopError::InvalidConfig {
        field,
        reason: reason.into(),
    }
}

impl LoopConfig {
    /// Checks the version and every range.
    ///
    /// # Errors
    /// [`LoopError::InvalidConfig`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if self.version != LOOP_CONFIG_VERSION {
            return Err(bad(
                "version",
                format!(
                    "is {} (this build reads {LOOP_CONFIG_VERSION})",
                    self.version
                ),
            ));
        }
        let positive: [(&'static str, usize); 7] = [
            ("max_candidates", self.max_candidates),
            ("min_neighbour_weight", self.min_neighbour_weight as usize),
            ("gms_grid", self.gms_grid),
            ("ransac_iterations", self.ransac_iterations),
            ("min_sim3_inliers", self.min_sim3_inliers),
            ("loop_neighbours", self.loop_neighbours),
            ("essential_iterations", self.essential_iterations),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(bad(field, "must be at least 1"));
            }
        }
        if self.min_ransac_inliers < 3 {
            return Err(bad(
                "min_ransac_inliers",
                "must be at least 3 (a Sim(3) takes 3 points)",
            ));
        }
        for (field, v) in [
            ("gms_alpha", f64::from(self.gms_alpha)),
            ("ransac_chi2", self.ransac_chi2),
            ("max_relative_3d_error", self.max_relative_3d_error),
            ("guided_radius_px", f64::from(self.guided_radius_px)),
            ("projection_radius_px", f64::from(self.projection_radius_px)),
            ("fuse_radius_px", f64::from(self.fuse_radius_px)),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("must be finite and positive, got {v}")));
            }
        }
        for (field, v) in [
            ("match_max_distance", self.match_max_distance),
            ("guided_max_distance", self.guided_max_distance),
            ("fuse_max_distance", self.fuse_max_distance),
        ] {
            if v > 256 {
                return Err(bad(
                    field,
                    format!("is {v} bits, more than the 256 of a descriptor"),
                ));
            }
        }
        Ok(())
    }

    /// Parses TOML (unknown fields refused) and validates; `source` names the file in errors.
    ///
    /// # Errors
    /// [`LoopError::Parse`] or [`LoopError::InvalidConfig`].
    pub fn from_toml(text: &str, source: &str) -> Result<Self> {
        let c: Self = toml::from_str(text).map_err(|e| LoopError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// The configuration as TOML (every field, defaults included).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip() {
        let c = LoopConfig::default();
        c.validate().unwrap();
        assert_eq!(LoopConfig::from_toml(&c.to_toml(), "defaults").unwrap(), c);
    }

    #[test]
    fn typos_and_ranges_are_named() {
        let e =
            LoopConfig::from_toml("version = 1\nmin_gms_inlier = 3\n", "loop.toml").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("loop.toml") && msg.contains("min_gms_inlier"),
            "{msg}"
        );
        let e = LoopConfig::from_toml("version = 1\nfuse_radius_px = -1.0\n", "x").unwrap_err();
        assert!(e.to_string().contains("fuse_radius_px"), "{e}");
        let e = LoopConfig::from_toml("version = 2\n", "x").unwrap_err();
        assert!(e.to_string().contains("version"), "{e}");
        let e = LoopConfig::from_toml("version = 1\nmin_ransac_inliers = 2\n", "x").unwrap_err();
        assert!(e.to_string().contains("min_ransac_inliers"), "{e}");
    }
}
