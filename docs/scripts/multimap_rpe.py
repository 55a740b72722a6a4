#!/usr/bin/env python3
"""Accuracy of `dkslam run` outputs over every map of a run, not only the final one.

A run that loses tracking starts new maps; its summary ATE covers only the final map, so two
settings that keep different maps are scored on different frames (a setting that keeps
tracking longer gets an ATE over a harder stretch, one that ends with a two-frame map gets
none). This script aligns every map with at least 10 poses (the final `trajectory_tum.txt` and
each `earlier_maps/map_NNN_trajectory_tum.txt`) to the run's `groundtruth_tum.txt` by its own
Sim(3) and scores the relative motion over 10-frame pairs inside a map (RPE: the translation
error in metres after that map's scale, and the rotation error in degrees).

    multimap_rpe.py [--fps F] RUN_DIR...              per run, and all runs together
    multimap_rpe.py [--fps F] --pair DIR_A DIR_B      the runs of the same name in two folders,
                                                      over only the frame pairs both track

--fps is the sequence's frame rate (timestamps to frame numbers): 20 for the room orbit and
EuRoC-like presets, 10 for the city loop and fast-motion.
"""

import argparse
import glob
import os
import sys

import numpy as np

STEP = 10


def load(path, fps):
    poses = {}
    with open(path) as f:
        for line in f:
            v = line.split()
            if len(v) != 8 or line.startswith("#"):
                continue
            poses[round(float(v[0]) * fps)] = np.array([float(x) for x in v[1:]])
    return poses


def rot(q):
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def umeyama(a, b):
    """s, R, t with b ~ s R a + t (least squares)."""
    ma, mb = a.mean(0), b.mean(0)
    A, B = a - ma, b - mb
    U, S, Vt = np.linalg.svd(B.T @ A / len(a))
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (A**2).sum(1).mean()
    return s, R, mb - s * R @ ma


def angle_deg(M):
    return np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1)))


def score(run, fps):
    """(tracked, frames, frames in maps of >= 10 poses, {frame: (rpe_t, rpe_r)})."""
    gt = load(os.path.join(run, "groundtruth_tum.txt"), fps)
    files = [os.path.join(run, "trajectory_tum.txt")]
    files += sorted(glob.glob(os.path.join(run, "earlier_maps", "*_trajectory_tum.txt")))
    pairs, in_maps = {}, 0
    for f in files:
        if not os.path.exists(f):
            continue
        est = load(f, fps)
        ks = sorted(k for k in est if k in gt)
        if len(ks) < 10:
            continue
        in_maps += len(ks)
        a = np.array([est[k][:3] for k in ks])
        b = np.array([gt[k][:3] for k in ks])
        s, R, _ = umeyama(a, b)
        have = set(ks)
        for k in ks:
            j = k + STEP
            if j not in have:
                continue
            Rek, Rej = R @ rot(est[k][3:]), R @ rot(est[j][3:])
            de = Rek.T @ (s * R @ (est[j][:3] - est[k][:3]))
            Rgk, Rgj = rot(gt[k][3:]), rot(gt[j][3:])
            dg = Rgk.T @ (gt[j][:3] - gt[k][:3])
            pairs[k] = (
                float(np.linalg.norm(de - dg)),
                float(angle_deg((Rek.T @ Rej).T @ (Rgk.T @ Rgj))),
            )
    import json

    with open(os.path.join(run, "summary.json")) as f:
        summary = json.load(f)
    return summary["tracked"], summary["frames"], in_maps, pairs


def stats(values):
    v = np.array(values)
    if v.size == 0:
        return "-"
    return "mean %.3f, 90th pct %.3f" % (v.mean(), np.percentile(v, 90))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--fps", type=float, default=20.0)
    p.add_argument("--pair", action="store_true")
    p.add_argument("dirs", nargs="+")
    args = p.parse_args()
    if args.pair:
        if len(args.dirs) != 2:
            sys.exit("--pair takes two folders")
        a_dir, b_dir = args.dirs
        ta, tb, ra, rb, runs = [], [], [], [], 0
        for name in sorted(os.listdir(a_dir)):
            da, db = os.path.join(a_dir, name), os.path.join(b_dir, name)
            if not (os.path.isfile(os.path.join(da, "summary.json")) and os.path.isfile(os.path.join(db, "summary.json"))):
                continue
            runs += 1
            pa, pb = score(da, args.fps)[3], score(db, args.fps)[3]
            for k in sorted(set(pa) & set(pb)):
                ta.append(pa[k][0])
                tb.append(pb[k][0])
                ra.append(pa[k][1])
                rb.append(pb[k][1])
        print("%d runs, %d frame pairs both track" % (runs, len(ta)))
        print("A %s: translation %s m; rotation %s deg" % (a_dir, stats(ta), stats(ra)))
        print("B %s: translation %s m; rotation %s deg" % (b_dir, stats(tb), stats(rb)))
        return
    tracked = frames = in_maps = 0
    t_all, r_all = [], []
    for d in args.dirs:
        tr, fr, im, pairs = score(d, args.fps)
        tracked, frames, in_maps = tracked + tr, frames + fr, in_maps + im
        t = [x[0] for x in pairs.values()]
        r = [x[1] for x in pairs.values()]
        t_all += t
        r_all += r
        print("%s\ttracked %d / %d\tin maps of >= 10 poses %d\tRPE%d translation %s\trotation %s" % (d, tr, fr, im, STEP, stats(t), stats(r)))
    print(
        "all %d runs\ttracked %.1f %%\tin maps %.1f %%\t%d pairs\ttranslation %s m\trotation %s deg"
        % (len(args.dirs), 100 * tracked / max(frames, 1), 100 * in_maps / max(frames, 1), len(t_all), stats(t_all), stats(r_all))
    )


if __name__ == "__main__":
    main()
