#!/usr/bin/env python3
"""Long runs (issue 26): memory, map size and frame rate over a long sequence.

Runs `dkslam run` on a dataset folder, samples its resident set size (VmRSS, VmHWM from
/proc) four times a second and reads its progress lines (every 50 frames: frames, keyframes,
landmarks, loops, earlier maps). Writes one CSV row per progress line; `--plot` draws the CSVs
of several runs into one PNG (matplotlib, a benchmark tool only: `pip install --target DIR
matplotlib` and PYTHONPATH=DIR).

    cargo run --release -p xtask -- synth --preset city-loop --frames 4400 --layout kitti \
        --out /tmp/city4400
    python3 xtask/scripts/longrun.py run --bin target/release/dkslam --dataset /tmp/city4400 \
        --out /tmp/long-sync --csv /tmp/long-sync.csv [-- --async]
    python3 xtask/scripts/longrun.py plot /tmp/long-sync.csv /tmp/long-async.csv \
        --png docs/img/long-run.png
"""

import argparse
import csv
import re
import subprocess
import sys
import threading
import time

PROGRESS = re.compile(
    r"^\s+(\d+)/(\d+) frames, ([\d.]+) frames/s, (\w+), (\d+) keyframes, (\d+) landmarks, "
    r"(\d+) loops(?:, (\d+) earlier maps?)?"
)


def rss_kb(pid):
    """(VmRSS, VmHWM) of `pid` in kB, or None once it has exited."""
    try:
        with open(f"/proc/{pid}/status") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
        return int(fields["VmRSS"].split()[0]), int(fields["VmHWM"].split()[0])
    except (OSError, KeyError, ValueError):
        return None


def run(args, extra):
    cmd = [args.bin, "run", "--dataset", "kitti", args.dataset, "--out", args.out] + extra
    start = time.monotonic()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    latest = {"rss": 0, "hwm": 0}
    done = threading.Event()

    def sample():
        while not done.is_set():
            r = rss_kb(proc.pid)
            if r:
                latest["rss"], latest["hwm"] = r
            time.sleep(0.25)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    rows = []
    for line in proc.stderr:
        m = PROGRESS.match(line)
        if not m:
            continue
        frames, _, _, state, kfs, lms, loops, earlier = m.groups()
        r = rss_kb(proc.pid)
        if r:
            latest["rss"], latest["hwm"] = r
        rows.append({
            "t_s": round(time.monotonic() - start, 3),
            "frames": int(frames),
            "rss_mb": round(latest["rss"] / 1024, 1),
            "hwm_mb": round(latest["hwm"] / 1024, 1),
            "keyframes": int(kfs),
            "landmarks": int(lms),
            "loops": int(loops),
            "earlier_maps": int(earlier or 0),
            "state": state,
        })
    code = proc.wait()
    done.set()
    for a, b in zip([None] + rows[:-1], rows):
        dt = b["t_s"] - (a["t_s"] if a else 0.0)
        df = b["frames"] - (a["frames"] if a else 0)
        b["fps_window"] = round(df / dt, 2) if dt > 0 else ""
    with open(args.csv, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()) if rows else ["t_s"])
        w.writeheader()
        w.writerows(rows)
    last = rows[-1] if rows else {}
    print(f"{args.csv}: exit {code}, {last.get('frames')} frames in {last.get('t_s')} s, "
          f"peak RSS {last.get('hwm_mb')} MB, {last.get('keyframes')} keyframes, "
          f"{last.get('landmarks')} landmarks, {last.get('earlier_maps')} earlier maps")
    return code


def plot(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for path in args.csvs:
        with open(path) as f:
            rows = list(csv.DictReader(f))
        name = path.rsplit("/", 1)[-1].removesuffix(".csv")
        fr = [int(r["frames"]) for r in rows]
        ax[0].plot(fr, [float(r["rss_mb"]) for r in rows], label=f"{name} RSS")
        ax[1].plot(fr, [int(r["keyframes"]) for r in rows], label=f"{name} keyframes")
        ax[1].plot(fr, [int(r["landmarks"]) / 100 for r in rows], "--",
                   label=f"{name} landmarks / 100")
        ax[2].plot(fr, [float(r["fps_window"] or 0) for r in rows], label=name)
    ax[0].set(xlabel="frame", ylabel="MB", title="resident memory")
    ax[1].set(xlabel="frame", title="current map")
    ax[2].set(xlabel="frame", ylabel="frames/s", title="frame rate (50-frame windows)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.png, dpi=90)
    print(f"wrote {args.png}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--bin", required=True)
    r.add_argument("--dataset", required=True, help="a KITTI-layout folder")
    r.add_argument("--out", required=True)
    r.add_argument("--csv", required=True)
    g = sub.add_parser("plot")
    g.add_argument("csvs", nargs="+")
    g.add_argument("--png", required=True)
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    args = p.parse_args(argv)
    if args.cmd == "run":
        sys.exit(run(args, extra))
    plot(args)


if __name__ == "__main__":
    main()
