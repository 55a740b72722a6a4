"""Trajectory metrics with evo's semantics (the same code as `cargo xtask eval`).

A trajectory is a file path (TUM, KITTI or EuRoC ground-truth CSV, detected from its
content) or a pair `(timestamps_ns, poses)` with poses an (n, 4, 4) `world_from_cam` array,
as `Slam.trajectory()` returns. Poses are paired by timestamp (at most `max_diff_s` apart,
evo's 0.01 s by default), or by line for two KITTI files without timestamps.

    stats = dkslam.eval.ate("gt.txt", slam.trajectory(), align="sim3")
    stats["rmse"], stats["scale"]
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Tuple, Union

import numpy as np

from . import _dkslam

__all__ = ["ate", "rpe"]

TrajectoryLike = Union[str, "os.PathLike[str]", Tuple[Any, Any]]


def _native(traj: TrajectoryLike, what: str) -> Any:
    if isinstance(traj, (str, os.PathLike)):
        return os.fspath(traj)
    try:
        t, poses = traj
    except (TypeError, ValueError):
        raise ValueError(
            f"{what}: expected a trajectory file path or (timestamps_ns, poses)"
        ) from None
    t = np.asarray(t, dtype=np.int64).reshape(-1)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"{what}: poses of shape {poses.shape} (expected (n, 4, 4))")
    return (t.tolist(), poses.reshape(-1, 16).tolist())


def ate(
    gt: TrajectoryLike,
    est: TrajectoryLike,
    align: Optional[str] = "sim3",
    max_diff_s: float = 0.01,
) -> Dict[str, Any]:
    """Absolute trajectory error on the positions (`evo_ape`, translation part).

    `align`: "sim3" (monocular: rotation, translation and scale, evo's `-as`), "se3" (`-a`)
    or None. Returns evo's statistics (rmse, mean, median, std, min, max, sse, count), the
    alignment's `scale` and the per-pose `errors` (metres).
    """
    return _dkslam.ate(_native(gt, "gt"), _native(est, "est"), align, max_diff_s)


def rpe(
    gt: TrajectoryLike,
    est: TrajectoryLike,
    delta: float = 1,
    delta_unit: str = "f",
    align: Optional[str] = None,
    all_pairs: bool = False,
    max_diff_s: float = 0.01,
) -> Dict[str, Dict[str, float]]:
    """Relative pose error (`evo_rpe`): pose pairs `delta` frames ("f") or metres ("m") apart,
    consecutive or `all_pairs` (`-a`/`--all_pairs`). Returns the statistics of the
    translation errors (`"trans"`, metres) and of the rotation angles (`"rot_deg"`)."""
    return _dkslam.rpe(
        _native(gt, "gt"),
        _native(est, "est"),
        float(delta),
        delta_unit,
        align,
        all_pairs,
        max_diff_s,
    )
