#!/usr/bin/env python3
"""Per-frame overhead of the Python bindings against the Rust API (issue 27).

For every frame, the wall time of `Slam.process` as Python sees it (the array checks, the
copy of the image into Rust, the report's conversion into numpy, the GIL) against the time the
Rust `Slam::process` spent inside the call (`report.times_ms["total"]`, measured in Rust from
the moment the image is handed over to the end of tracking and mapping). The images are read
and decoded before the timing, so decoding counts on neither side.

    python crates/dkslam-py/bench/overhead.py ../shared/data/kitti/06-first51 [--repeat 3]
    python crates/dkslam-py/bench/overhead.py --synthetic room-orbit --frames 200
"""

from __future__ import annotations

import argparse
import statistics
import time

import dkslam


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("kitti", nargs="?", help="a KITTI sequence folder")
    ap.add_argument("--synthetic", help="a synthetic preset instead")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if args.kitti:
        seq = dkslam.datasets.kitti(args.kitti)
    else:
        seq = dkslam.datasets.synthetic(args.synthetic or "room-orbit", frames=args.frames)
    frames = [seq[i] for i in range(len(seq))]
    h, w = frames[0][0].shape
    print(f"{seq.name}: {len(frames)} frames of {w}x{h}, {args.repeat} runs, sync mode")
    overheads, walls, insides = [], [], []
    for run in range(args.repeat):
        slam = dkslam.Slam(camera=seq.camera)
        for image, t_ns in frames:
            t0 = time.perf_counter()
            r = slam.process(image, t_ns)
            wall = (time.perf_counter() - t0) * 1e3
            inside = r.times_ms["total"]
            walls.append(wall)
            insides.append(inside)
            overheads.append(wall - inside)
        t0 = time.perf_counter()
        slam.trajectory()
        traj_ms = (time.perf_counter() - t0) * 1e3
    med = statistics.median
    q = statistics.quantiles(overheads, n=20)
    print(f"per frame, median over {len(walls)}: Python wall {med(walls):.2f} ms, "
          f"inside Rust {med(insides):.2f} ms")
    print(f"overhead: median {med(overheads):.3f} ms, 95th percentile {q[-1]:.3f} ms, "
          f"{100 * med(overheads) / med(insides):.2f} % of the frame time")
    print(f"trajectory() of {len(frames)} frames: {traj_ms:.2f} ms")


if __name__ == "__main__":
    main()
