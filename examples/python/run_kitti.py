#!/usr/bin/env python3
"""Runs dkslam on a KITTI odometry folder, prints the ATE and plots the trajectory.

    pip install target/wheels/dkslam-*.whl matplotlib     # after `cargo xtask wheel --release`
    python examples/python/run_kitti.py ../shared/data/kitti/06-first51 --plot kitti06.png

The folder holds image_0/, times.txt and calib.txt, and poses.txt (or ../../poses/NN.txt) for
the ground truth. With --async the frames go through dkslam.AsyncSlam.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

import dkslam


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", help="KITTI sequence folder (image_0/, times.txt, calib.txt)")
    ap.add_argument("--config", help="dkslam TOML configuration (default: the built-in one)")
    ap.add_argument("--async", dest="use_async", action="store_true", help="use AsyncSlam")
    ap.add_argument("--plot", default="trajectory.png", help="output figure (default %(default)s)")
    ap.add_argument("--save", help="also write the trajectory here (KITTI format)")
    args = ap.parse_args()

    seq = dkslam.datasets.kitti(args.folder)
    print(f"{seq.name}: {len(seq)} frames, camera {seq.camera}")
    start = time.perf_counter()
    if args.use_async:
        runner = dkslam.AsyncSlam(args.config, camera=seq.camera)
        for image, t_ns in seq:
            runner.submit(image, t_ns)
        slam, reports = runner.finish()
    else:
        slam = dkslam.Slam(args.config, camera=seq.camera)
        reports = []
        for image, t_ns in seq:
            r = slam.process(image, t_ns)
            reports.append(r)
            if r.loop_closed:
                print(f"frame {r.index}: loop closed")
    seconds = time.perf_counter() - start
    tracked = sum(r.is_tracked for r in reports)
    print(f"{slam.frames} frames in {seconds:.1f} s ({slam.frames / seconds:.1f} frames/s), "
          f"map {slam.map_counts()}")
    print(f"tracked {tracked} of {slam.frames} frames")

    t_est, poses = slam.trajectory()
    if args.save:
        slam.save_trajectory(args.save, format="kitti")
    if seq.ground_truth is None:
        print("no ground truth: no ATE", file=sys.stderr)
        return 0
    if len(t_est) < 3:
        print(f"only {len(t_est)} poses: no ATE", file=sys.stderr)
        return 1
    ate = dkslam.eval.ate(seq.ground_truth, (t_est, poses), align="sim3")
    print(f"ATE (Sim(3)): rmse {ate['rmse']:.4f} m over {ate['count']} poses, "
          f"scale {ate['scale']:.4f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # Plot the estimate aligned as the ATE aligned it: re-derive the Sim(3) from the pairs.
    t_gt, gt = seq.ground_truth
    by_t = {int(t): p for t, p in zip(t_gt, gt)}
    pairs = [(by_t[int(t)][:3, 3], p[:3, 3]) for t, p in zip(t_est, poses) if int(t) in by_t]
    g = np.array([a for a, _ in pairs])
    e = np.array([b for _, b in pairs])
    r, s, t = umeyama(e, g)
    aligned = (s * (r @ e.T)).T + t
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(gt[:, 0, 3], gt[:, 2, 3], "k--", label="ground truth")
    ax.plot(aligned[:, 0], aligned[:, 2], "b-", label=f"dkslam (ATE {ate['rmse']:.3f} m)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title(seq.name)
    fig.savefig(args.plot, dpi=120, bbox_inches="tight")
    print(f"wrote {args.plot}")
    return 0


def umeyama(src: np.ndarray, dst: np.ndarray):
    """Rotation, scale and translation with dst ~ s R src + t (Umeyama 1991)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1
    r = u @ sign @ vt
    s = np.trace(np.diag(d) @ sign) / xs.var(0).sum()
    return r, s, mu_d - s * r @ mu_s


if __name__ == "__main__":
    sys.exit(main())
