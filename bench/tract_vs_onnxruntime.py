#!/usr/bin/env python3
"""tract (inside `eepnet features`) against onnxruntime on the same ONNX files, in one run.

    bench/run tract_vs_onnxruntime [--models models/eepnet-tiny.onnx ...]

Both run the feature extractor on the same inputs (a real-looking random crop and map) after a
warm-up; the median over `--repeats` runs is reported. each runtime is measured on 1 thread (the like-for-like figure) and on
every core (tract's rayon executor, `eepnet features --threads 0`, as `demo` and `register` run
it; onnxruntime's default thread pool). The last line is one JSON object; `tract_ms` and
`onnxruntime_ms` are the first model's (the shipped one) single-thread medians,
`tract_all_threads_ms` and `onnxruntime_default_threads_ms` the all-core ones.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import numpy as np
import onnxruntime as ort
from common import eepnet_binary

ROOT = pathlib.Path(__file__).resolve().parents[1]


def ort_ms(path, cam, refl, threads, repeats):
    so = ort.SessionOptions()
    so.log_severity_level = 3
    if threads:
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
    s = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    feed = {"camera": cam[None, None], "reflectance": refl[None, None]}
    s.run(None, feed)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        s.run(None, feed)
        ts.append((time.perf_counter() - t) * 1e3)
    return statistics.median(ts)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", nargs="+", default=[str(ROOT / "models" / "eepnet-micro-sep-h32-corridor2.onnx"), str(ROOT / "models" / "eepnet-micro-cpu.onnx"), str(ROOT / "models" / "eepnet-micro.onnx")])
    p.add_argument("--repeats", type=int, default=20)
    a = p.parse_args()
    rng = np.random.default_rng(0)
    cam = (rng.random((160, 512)) * 255).astype(np.float32)
    refl = (rng.random((64, 1024)) * 255 * (rng.random((64, 1024)) < 0.6)).astype(np.float32)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        (tmp / "c.f32").write_bytes(cam.tobytes())
        (tmp / "r.f32").write_bytes(refl.tobytes())
        def tract(m, threads):
            out = subprocess.run([eepnet_binary(), "features", "--model", m, "--camera", str(tmp / "c.f32"),
                                  "--reflectance", str(tmp / "r.f32"), "--repeats", str(a.repeats),
                                  "--threads", str(threads)],
                                 check=True, capture_output=True, text=True)
            return json.loads(out.stdout.strip().splitlines()[-1])

        for m in a.models:
            t = tract(m, 1)
            rows.append({"model": pathlib.Path(m).name, "config": t["config"], "tract_ms": t["ms_median"],
                         "tract_all_threads_ms": tract(m, 0)["ms_median"],
                         "onnxruntime_ms": ort_ms(m, cam, refl, 1, a.repeats),
                         "onnxruntime_default_threads_ms": ort_ms(m, cam, refl, 0, a.repeats)})
    print(f"{'model':28} {'config':8} {'tract 1T':>10} {'tract all':>10} {'ort 1T':>10} {'ort all':>10} "
          f"{'ratio 1T':>9}")
    for r in rows:
        print(f"{r['model']:28} {r['config']:8} {r['tract_ms']:10.1f} {r['tract_all_threads_ms']:10.1f} "
              f"{r['onnxruntime_ms']:10.1f} {r['onnxruntime_default_threads_ms']:10.1f} "
              f"{r['tract_ms'] / r['onnxruntime_ms']:9.2f}")
    first = rows[0]
    print(json.dumps({"tract_ms": first["tract_ms"], "onnxruntime_ms": first["onnxruntime_ms"],
                      "tract_all_threads_ms": first["tract_all_threads_ms"],
                      "onnxruntime_default_threads_ms": first["onnxruntime_default_threads_ms"],
                      "model": first["model"], "models": rows, "cpu_count": os.cpu_count()}))


if __name__ == "__main__":
    main()
