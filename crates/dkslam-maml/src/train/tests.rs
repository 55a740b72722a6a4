//! Tests of the training loop's helpers.

use super::*;
use crate::config::{InnerStart, MamlConfig, OuterOptimizer};

fn maml(task_by: TaskBy) -> MamlConfig {
    MamlConfig {
        enabled: true,
        tasks: 4,
        inner_steps: 1,
        inner_lr: 0.01,
        inner_start: InnerStart::Task,
        outer_optimizer: OuterOptimizer::Adam,
        task_by,
    }
}

#[test]
fn environment_tasks_draw_support_and_query_from_one_pool() {
    let sizes = [5, 300, 40];
    let mc = maml(TaskBy::Environment);
    let mut rng = Rng::new(11);
    let mut seen = [0usize; 3];
    for _ in 0..200 {
        let picks = draw_batch(&sizes, 16, Some(&mc), &mut rng);
        assert_eq!(picks.len(), 16);
        // 4 tasks of 2 support images, then the same 4 tasks' 2 query images.
        let (support, query) = picks.split_at(8);
        for (s, q) in support.chunks(2).zip(query.chunks(2)) {
            let e = s[0].0;
            assert!(s.iter().chain(q).all(|&(p, i)| p == e && i < sizes[e]));
            seen[e] += 1;
        }
    }
    // Environments are drawn in proportion to their size.
    assert!(seen[1] > seen[2] && seen[2] > seen[0], "{seen:?}");
}

#[test]
fn image_tasks_mix_pools_and_one_pool_keeps_the_original_draw() {
    let mut rng = Rng::new(3);
    let picks = draw_batch(&[50, 50], 400, Some(&maml(TaskBy::Image)), &mut rng);
    let first = picks.iter().filter(|p| p.0 == 0).count();
    assert!((150..250).contains(&first), "{first}");
    // One pool: the same items as drawing `below(n)` in turn.
    let (mut a, mut b) = (Rng::new(9), Rng::new(9));
    let picks = draw_batch(&[37], 8, None, &mut a);
    let want: Vec<_> = (0..8).map(|_| (0, b.below(37))).collect();
    assert_eq!(picks, want);
}
