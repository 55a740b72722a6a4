//! The metrics must reproduce published outputs of kitti-odom-eval and evo on their own inputs
//! (`../shared/data/eval-reference/`). When the shared data is absent the tests say so; on CI
//! (env `CI` set) its absence is a failure.

#![allow(clippy::unwrap_used)] // Test code: a failed unwrap is a failed test.

use std::path::{Path, PathBuf};

use dkslam_data::metrics::{self, Association, Delta};
use dkslam_data::{read_trajectory, testdata, TrajectoryFormat};
use dkslam_geom::AlignmentKind;

fn reference_dir() -> Option<PathBuf> {
    testdata::shared_data_at("eval-reference")
}

fn assert_rel(name: &str, got: f64, want: f64, rel: f64) {
    let err = ((got - want) / want).abs();
    assert!(
        err <= rel,
        "{name}: got {got:.15}, reference {want:.15}, relative error {err:e} > {rel:e}"
    );
}

#[test]
fn kitti_odom_eval_7dof_sequences_09_and_10() {
    let Some(root) = reference_dir() else { return };
    let root = root.join("kitti-odom-eval");
    // seq, t_err %, r_err deg/100 m, ATE m, RPE trans m, RPE rot deg (published, --align 7dof).
    let refs = [
        (
            "09",
            2.884112511407129,
            0.24905618674615418,
            8.38661922878607,
            0.34341307706920193,
            0.0633886066529585,
        ),
        (
            "10",
            3.297839536933298,
            0.3045899519453301,
            6.630158107185018,
            0.04735256371856307,
            0.06626406473816236,
        ),
    ];
    for (seq, t, r, ate, rpe_t, rpe_r) in refs {
        let gt = read_trajectory(
            &root.join(format!("gt_poses/{seq}.txt")),
            TrajectoryFormat::Kitti,
        )
        .unwrap();
        let est = read_trajectory(
            &root.join(format!("result/example_0/{seq}.txt")),
            TrajectoryFormat::Kitti,
        )
        .unwrap();
        let res = metrics::kitti_odometry(&gt, &est, Some(AlignmentKind::Sim3)).unwrap();
        assert_rel(&format!("{seq} t_err"), res.t_rel_percent, t, 1e-9);
        assert_rel(&format!("{seq} r_err"), res.r_rel_deg_per_100m, r, 1e-9);
        assert_rel(&format!("{seq} ATE"), res.ate_m, ate, 1e-9);
        assert_rel(&format!("{seq} RPE trans"), res.rpe_trans_m, rpe_t, 1e-9);
        assert_rel(&format!("{seq} RPE rot"), res.rpe_rot_deg, rpe_r, 1e-9);
    }
}

fn evo_ape(dir: &Path, format: TrajectoryFormat, gt: &str, est: &str, kind: AlignmentKind) -> f64 {
    let gt = read_trajectory(&dir.join(gt), format).unwrap();
    let est = read_trajectory(&dir.join(est), format).unwrap();
    let how = match format {
        TrajectoryFormat::Kitti => Association::Frame,
        _ => Association::default(),
    };
    let pairs = metrics::associate(&gt, &est, how).unwrap();
    metrics::ate(&pairs, Some(kind)).unwrap().stats.rmse
}

#[test]
fn evo_ape_and_rpe_reference_values() {
    let Some(root) = reference_dir() else { return };
    let dir = root.join("evo");
    use AlignmentKind::{Se3, Sim3};
    use TrajectoryFormat::{Kitti, Tum};
    let cases = [
        (Kitti, "KITTI_00_gt.txt", "KITTI_00_ORB.txt", Se3, 1.303450),
        (Kitti, "KITTI_00_gt.txt", "KITTI_00_ORB.txt", Sim3, 0.937709),
        (
            Kitti,
            "KITTI_00_gt.txt",
            "KITTI_00_SPTAM.txt",
            Se3,
            3.738488,
        ),
        (
            Tum,
            "fr2_desk_groundtruth.txt",
            "fr2_desk_ORB_kf_mono.txt",
            Sim3,
            0.007729,
        ),
        (
            Tum,
            "freiburg1_xyz-groundtruth.txt",
            "freiburg1_xyz-ORB_kf_mono.txt",
            Sim3,
            0.009755,
        ),
        (Tum, "V101_gt.txt", "V101_openvins.txt", Se3, 0.052102),
    ];
    for (format, gt, est, kind, want) in cases {
        let got = evo_ape(&dir, format, gt, est, kind);
        assert!(
            (got - want).abs() <= 1e-6,
            "evo_ape {format} {gt} {est} {kind:?}: got {got:.9}, reference {want}"
        );
    }
    // evo_rpe kitti KITTI_00_gt.txt KITTI_00_ORB.txt -a --delta 100 --delta_unit m
    let gt = read_trajectory(&dir.join("KITTI_00_gt.txt"), Kitti).unwrap();
    let est = read_trajectory(&dir.join("KITTI_00_ORB.txt"), Kitti).unwrap();
    let pairs = metrics::associate(&gt, &est, Association::Frame).unwrap();
    let rpe = metrics::rpe(&pairs, Delta::Meters(100.0), Some(Se3), false).unwrap();
    assert!(
        (rpe.trans.rmse - 1.193976).abs() <= 1e-6,
        "evo_rpe: got {:.9}, reference 1.193976",
        rpe.trans.rmse
    );
}
