//! Pose graphs from files: sphere2500 converges to the ground truth's cost level.

mod common;

use common::shared_data;

use dkslam_ba::{io, PoseGraphOptions};

#[test]
fn sphere2500_converges_to_the_ground_truth_cost_level() {
    let Some(data) = shared_data() else { return };
    let noisy = io::read_pose_graph(&data.join("posegraph/gtsam_sphere2500.txt")).expect("reads");
    let truth = io::read_pose_graph(&data.join("posegraph/gtsam_sphere2500_groundtruth.txt"))
        .expect("reads");
    assert_eq!(noisy.graph.nodes.len(), 2500);
    assert_eq!(noisy.graph.edges.len(), 4949);
    assert_eq!(noisy.ids, truth.ids);
    // The noisy measurements evaluated at the true poses.
    let mut at_truth = noisy.graph.clone();
    at_truth.nodes = truth.graph.nodes.clone();
    let truth_cost = at_truth.cost();
    let mut g = noisy.graph.clone();
    let report = g.optimize(&PoseGraphOptions::default()).expect("solves");
    eprintln!("sphere2500: {report:?}, cost at ground truth {truth_cost}");
    assert!(report.termination.is_converged(), "{report:?}");
    assert!(report.initial_cost > 100.0 * truth_cost);
    assert!(
        report.final_cost <= truth_cost,
        "{} vs truth {truth_cost}",
        report.final_cost
    );
    // The poses move to the truth: mean position error (both anchored at node 0).
    let mean_error = |nodes: &[dkslam_geom::Se3]| {
        nodes
            .iter()
            .zip(&truth.graph.nodes)
            .map(|(a, b)| (a.translation - b.translation).norm())
            .sum::<f64>()
            / nodes.len() as f64
    };
    let (before, after) = (mean_error(&noisy.graph.nodes), mean_error(&g.nodes));
    eprintln!("mean position error: start {before:.3}, optimised {after:.3}");
    assert!(after < 0.1 * before, "{before} -> {after}");
}
