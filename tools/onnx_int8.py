#!/usr/bin/env python3
"""Quantises a model's convolutions to int8 (onnxruntime's static quantisation), to time it in
tract (issue 26's int8 route; docs/network.md has the measurement):

    tools/venv train   # onnx and onnxruntime
    python tools/onnx_int8.py models/eepnet-micro.onnx /tmp/micro-int8.onnx [--format qdq|qoperator]
    eepnet features --model /tmp/micro-int8.onnx --repeats 20

Weights int8 per channel, activations uint8, calibrated on eight random inputs shaped like a
camera crop (grey 0..255) and a reflectance map (60 % of the pixels filled): enough to time the
graph, not to ship it (a shipped int8 model would be calibrated on real crops and maps, and its
matches checked). The model's `eepnet.*` initializers (matching weights, its configuration),
which the quantiser drops as unused, and its metadata are copied back, so `eepnet` loads it.
"""
import argparse

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationDataReader,
    QuantFormat,
    QuantType,
    quantize_static,
)


class RandomInputs(CalibrationDataReader):
    """Eight seeded random crops and maps of the model's input shapes."""

    def __init__(self, n=8):
        rng = np.random.default_rng(0)
        self.items = iter(
            {
                "camera": (rng.random((1, 1, 160, 512)) * 255).astype(np.float32),
                "reflectance": (
                    rng.random((1, 1, 64, 1024)) * 255 * (rng.random((1, 1, 64, 1024)) < 0.6)
                ).astype(np.float32),
            }
            for _ in range(n)
        )

    def get_next(self):
        return next(self.items, None)


def keep_eepnet_entries(src, dst):
    """Copies `src`'s `eepnet.*` initializers and metadata into `dst` (in place)."""
    m0, m1 = onnx.load(src), onnx.load(dst)
    have = {t.name for t in m1.graph.initializer}
    for t in m0.graph.initializer:
        if t.name.startswith("eepnet.") and t.name not in have:
            m1.graph.initializer.append(t)
    del m1.metadata_props[:]
    m1.metadata_props.extend(m0.metadata_props)
    onnx.save(m1, dst)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--format", choices=["qdq", "qoperator"], default="qdq")
    a = p.parse_args()
    fmt = QuantFormat.QDQ if a.format == "qdq" else QuantFormat.QOperator
    quantize_static(
        a.src,
        a.dst,
        RandomInputs(),
        quant_format=fmt,
        per_channel=True,
        activation_type=QuantType.QUInt8,
        weight_type=QuantType.QInt8,
        op_types_to_quantize=["Conv"],
    )
    keep_eepnet_entries(a.src, a.dst)
    print(f"wrote {a.dst} ({a.format})")


if __name__ == "__main__":
    main()
