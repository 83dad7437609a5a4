#!/usr/bin/env python3
"""Rewrites an exported model's bilinear x2 upsampling for tract (`train/eepnet_train/onnx_lerp.py`
has what and why; `train/export.py` applies it to new exports):

    tools/venv train   # onnx and onnxruntime
    python tools/onnx_resize_to_lerp.py models/eepnet-micro.onnx /tmp/micro-lerp.onnx

It writes OUT only when every `Resize` is a bilinear x2, and prints the largest difference between
the two models' outputs under onnxruntime on random inputs of the model's own shapes.
"""
import pathlib
import sys

import numpy as np
import onnx

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "train"))
from eepnet_train.onnx_lerp import NotBilinearX2, rewrite_resize  # noqa: E402


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: onnx_resize_to_lerp.py IN.onnx OUT.onnx")
    src, dst = sys.argv[1], sys.argv[2]
    m = onnx.load(src)
    try:
        m, n = rewrite_resize(m)
    except NotBilinearX2 as e:
        sys.exit(f"{src}: {e}; nothing written")
    onnx.checker.check_model(m)
    onnx.save(m, dst)
    print(f"replaced {n} Resize nodes -> {dst}")

    import onnxruntime as ort

    so = ort.SessionOptions()
    so.log_severity_level = 3
    a = ort.InferenceSession(src, so, providers=["CPUExecutionProvider"])
    b = ort.InferenceSession(dst, so, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    feed = {i.name: (rng.random([d if isinstance(d, int) else 1 for d in i.shape]) * 255).astype(np.float32)
            for i in a.get_inputs()}
    for o, x, y in zip(a.get_outputs(), a.run(None, feed), b.run(None, feed)):
        print(f"{o.name}: max |difference| {float(np.abs(x - y).max()):.2e} (max |value| {float(np.abs(x).max()):.3f})")


if __name__ == "__main__":
    main()
