"""Peer timing for `cargo xtask bench features`: OpenCV's ORB on the same frames, 1 thread.

Run by xtask with the pip package opencv-python-headless on PYTHONPATH (it is not a dependency
of dkslam). Prints one JSON object a line: {"name", "ms_median", "ms_min", "keypoints"}.

usage: opencv_orb.py --keypoints N --levels L --scale S --repeats R IMAGE...
"""
import argparse
import json
import statistics
import time

import cv2


def timed(f, repeats):
    f()  # warm-up
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = f()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), min(times), out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--keypoints", type=int, default=2000)
    p.add_argument("--levels", type=int, default=8)
    p.add_argument("--scale", type=float, default=1.2)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("images", nargs="+")
    a = p.parse_args()
    cv2.setNumThreads(1)
    for path in a.images:
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise SystemExit(f"{path}: cannot read the image")
        h, w = img.shape
        rows = []
        orb = cv2.ORB_create(nfeatures=a.keypoints, scaleFactor=a.scale, nlevels=a.levels,
                             fastThreshold=20)
        rows.append((f"ORB {a.keypoints} keypoints, {a.levels} levels",
                     lambda: orb.detectAndCompute(img, None)[0]))
        fast = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True)
        rows.append(("FAST-9 level 0, threshold 20", lambda: fast.detect(img)))

        def pyramid():
            levels = [img]
            for i in range(1, a.levels):
                s = a.scale ** i
                levels.append(cv2.resize(img, (round(w / s), round(h / s)),
                                         interpolation=cv2.INTER_LINEAR))
            return levels
        rows.append((f"pyramid {a.levels} levels", pyramid))
        for name, f in rows:
            med, best, out = timed(f, a.repeats)
            print(json.dumps({"image": f"{w}x{h}", "name": f"OpenCV {cv2.__version__} {name}",
                              "ms_median": round(med, 3), "ms_min": round(best, 3),
                              "keypoints": len(out) if name.startswith(("ORB", "FAST")) else None}))


if __name__ == "__main__":
    main()
