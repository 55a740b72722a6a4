#!/usr/bin/env python3
"""Static int8 quantisation of a dkslam keypoint model (issue 24).

Run it through `cargo xtask quantize --model IN.onnx --out OUT.onnx [--images DIR]`, which
makes a virtual environment under target/py-quant with ONNX Runtime (the version dkslam loads),
onnx, numpy and Pillow from PyPI. None of them is a dependency of dkslam: the result is an
ordinary ONNX file that ONNX Runtime's CPU provider runs with its int8 kernels (VNNI where the
CPU has it).

What it does:
1. ONNX Runtime's pre-processing folds each BatchNormalization into its convolution.
2. Calibration: CALIB images drawn (seeded) from the image files under --images, converted to
   grey in [0, 1] as dkslam feeds the network, each at one of four pyramid scales (1, 1/1.2,
   1/1.44, 1/1.728), cropped to multiples of 8. Min/max ranges of every activation.
3. QDQ format, per-channel symmetric int8 weights, uint8 activations. `--keep NAME,...`
   leaves the named convolutions in float (e.g. the heads' last 1x1 layers).
4. The dkslam manifest is kept; its training run gains `quantized(...)` so that every table
   that prints it shows which model it was.
"""
import argparse
import os
import random
import sys


def fail(msg):
    print(f"quantize.py: {msg}", file=sys.stderr)
    sys.exit(2)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, help="float dkslam model (.onnx)")
    ap.add_argument("--out", required=True, help="where to write the int8 model")
    ap.add_argument("--images", required=True, help="folder searched for .jpg/.png calibration images")
    ap.add_argument("--calib", type=int, default=48, help="calibration images (default 48)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", default="", help="comma-separated node names left in float")
    a = ap.parse_args()

    import numpy as np
    import onnx
    from PIL import Image
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat,
                                          QuantType, quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not os.path.isfile(a.model):
        fail(f"{a.model}: no such model file")
    try:
        model = onnx.load(a.model)
    except Exception as e:  # noqa: BLE001 - any parse error is reported with the file
        fail(f"{a.model}: not an ONNX model ({e})")
    meta = {p.key: p.value for p in model.metadata_props}
    if meta.get("dkslam.model_format") != "dkslam-keypoints-v1":
        fail(f"{a.model}: no dkslam manifest (metadata key dkslam.model_format missing or wrong)")
    if any(n.op_type in ("QuantizeLinear", "DequantizeLinear") for n in model.graph.node):
        fail(f"{a.model}: already quantised")

    files = []
    for root, _, names in os.walk(a.images):
        files += [os.path.join(root, n) for n in names
                  if n.lower().endswith((".jpg", ".jpeg", ".png"))]
    files.sort()
    if len(files) == 0:
        fail(f"{a.images}: no .jpg or .png images found")
    random.seed(a.seed)
    files = random.sample(files, min(a.calib, len(files)))

    scales = [1.0, 1 / 1.2, 1 / 1.44, 1 / 1.728]

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.i = 0

        def get_next(self):
            while self.i < len(files):
                f, s = files[self.i], scales[self.i % len(scales)]
                self.i += 1
                try:
                    im = Image.open(f).convert("L")
                except Exception as e:  # noqa: BLE001
                    print(f"quantize.py: skipping {f}: {e}", file=sys.stderr)
                    continue
                w, h = int(im.width * s) // 8 * 8, int(im.height * s) // 8 * 8
                if w < 16 or h < 16:
                    continue
                im = im.resize((w, h), Image.BILINEAR)
                x = np.asarray(im, dtype=np.float32) / 255.0
                return {"image": x[None, None]}
            return None

    pre = a.out + ".pre.onnx"
    quant_pre_process(a.model, pre, skip_symbolic_shape=True)
    keep = [k for k in a.keep.split(",") if k]
    quantize_static(pre, a.out, Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=keep)
    os.remove(pre)

    q = onnx.load(a.out)
    note = (f"quantized(int8 QDQ per-channel, min-max over {len(files)} images of "
            f"{os.path.basename(os.path.normpath(a.images))}, seed {a.seed}"
            + (f", float: {','.join(keep)}" if keep else "") + ")")
    props = {p.key: p for p in q.metadata_props}
    if "dkslam.training_run" not in props:
        fail(f"{a.out}: the quantiser dropped the manifest")
    props["dkslam.training_run"].value = meta["dkslam.training_run"] + " " + note
    for k in ("onnx.infer", "onnx.quant.pre_process"):
        if k in props:
            q.metadata_props.remove(props[k])
    onnx.save(q, a.out)
    n_q = sum(n.op_type == "QuantizeLinear" for n in q.graph.node)
    print(f"wrote {a.out}: {n_q} quantised activations, {len(files)} calibration images; "
          f"training run '{props['dkslam.training_run'].value}'")


if __name__ == "__main__":
    main()
