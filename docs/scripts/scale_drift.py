#!/usr/bin/env python3
"""Scale drift and ATE of `cargo xtask eval coarse` runs on KITTI (docs/benchmarks.md, "The
coarse stage, frame by frame"). Needs numpy (an analysis script, not a dependency of dkslam).

    python3 docs/scripts/scale_drift.py ../shared/data/kitti/06-first51/poses.txt OUT/runs/*

Each run folder is named as `eval coarse` names it (`...-START-sSEED`) and holds
`trajectory_kitti.txt` and `summary.json`. Drift: the mean ratio of the estimated to the true
step over the run's last five frames divided by that over its first five (1 = none). Prints
one line per run, then per extractor the correlation of |log drift| with the Sim(3) ATE.
"""
import json
import os
import sys

import numpy as np


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    gt = np.loadtxt(sys.argv[1]).reshape(-1, 3, 4)[:, :, 3]
    rows = []
    for d in sys.argv[2:]:
        name = os.path.basename(os.path.normpath(d))
        try:
            start = int(name.split("-")[-2])
        except (IndexError, ValueError):
            sys.exit(f"{d}: expected a folder named ...-START-sSEED")
        est = np.loadtxt(os.path.join(d, "trajectory_kitti.txt")).reshape(-1, 3, 4)[:, :, 3]
        truth = gt[start : start + len(est)]
        if len(truth) != len(est) or len(est) < 11:
            sys.exit(f"{d}: {len(est)} poses, {len(truth)} ground-truth poses from frame {start}")
        step = np.linalg.norm(np.diff(est, axis=0), axis=1)
        true_step = np.maximum(np.linalg.norm(np.diff(truth, axis=0), axis=1), 1e-9)
        ratio = step / true_step
        drift = ratio[-5:].mean() / ratio[:5].mean()
        with open(os.path.join(d, "summary.json")) as f:
            ate = json.load(f)["ate_sim3_m"]
        rows.append((name, ate, drift))
        print(f"{name}\tATE {ate:.3f} m\tdrift {drift:.3f}")
    for ext in sorted({r[0].split("-")[2] for r in rows if r[0].count("-") >= 4}):
        sel = [r for r in rows if r[0].split("-")[2] == ext and r[1] is not None]
        if len(sel) > 2:
            c = np.corrcoef([abs(np.log(r[2])) for r in sel], [r[1] for r in sel])[0, 1]
            print(f"{ext}: {len(sel)} runs, corr(|log drift|, ATE) = {c:.2f}, "
                  f"median |drift - 1| = {np.median([abs(r[2] - 1) for r in sel]):.3f}")


if __name__ == "__main__":
    main()
