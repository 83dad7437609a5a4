#!/usr/bin/env python3
"""Exports a checkpoint to the ONNX file `eepnet` runs with tract.

    train/.venv/bin/python train/export.py --ckpt runs/tiny/ckpt.pt --out models/eepnet-tiny.onnx

The file holds the feature extractor at fixed shapes: inputs `camera` 1x1x160x512 and
`reflectance` 1x1x64x1024 (the core's crop and map, 0..255), outputs `desc_camera` 1x64x40x128
and `desc_reflectance` 1x64x16x256 (stride 4, L2-normalised). The matching layer's weights, in
the core's layout (`eepnet_core::matching::weights_len`), are the float initializer
`eepnet.matching_weights`; the view head's `C + 1` weights (`w`, then `b`;
`eepnet_core::frontend::window`) are `eepnet.view_weights`; metadata keys `eepnet.*` give the
config, stride and dim. Bilinear x2 upsampling is rewritten as slices and multiply-adds for
tract (`eepnet_train/onnx_lerp.py`; a model with another upsampling keeps its `Resize`). The
export is checked against onnxruntime (max |diff| < 1e-4) before it is written.
"""
from __future__ import annotations

import argparse
import os
import pathlib
import sys

import numpy as np
import onnx
import torch
from onnx import numpy_helper

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from eepnet_train.model import CONFIGS, FeatureNet, MatchingLayer, ViewHead  # noqa: E402
from eepnet_train.onnx_lerp import NotBilinearX2, rewrite_resize  # noqa: E402

WEIGHTS = "eepnet.matching_weights"
VIEW_WEIGHTS = "eepnet.view_weights"


def load(ckpt: str):
    ck = torch.load(ckpt, map_location="cpu", weights_only=False)
    cfg = CONFIGS[ck["config"]]
    net = FeatureNet(cfg)
    matcher = MatchingLayer(cfg.dim)
    net.load_state_dict({k[4:]: v for k, v in ck["model"].items() if k.startswith("net.")})
    matcher.load_state_dict({k[8:]: v for k, v in ck["model"].items() if k.startswith("matcher.")})
    view_sd = {k[5:]: v for k, v in ck["model"].items() if k.startswith("view.")}
    view = None
    if view_sd:
        view = ViewHead(cfg.dim)
        view.load_state_dict(view_sd)
    matcher.view = view
    return ck, net.eval(), matcher.eval()


def export(net: FeatureNet, matcher: MatchingLayer, out: pathlib.Path, meta: dict[str, str]):
    cam = torch.rand(1, 1, 160, 512) * 255
    refl = torch.rand(1, 1, 64, 1024) * 255
    tmp = out.with_suffix(".tmp.onnx")
    torch.onnx.export(
        net, (cam, refl), str(tmp), input_names=["camera", "reflectance"],
        output_names=["desc_camera", "desc_reflectance"], opset_version=17, dynamo=False,
    )
    m = onnx.load(str(tmp))
    w = matcher.flat_weights().numpy().astype(np.float32)
    m.graph.initializer.append(numpy_helper.from_array(w, WEIGHTS))
    view = getattr(matcher, "view", None)
    if view is not None:
        vw = view.flat_weights().numpy().astype(np.float32)
        m.graph.initializer.append(numpy_helper.from_array(vw, VIEW_WEIGHTS))
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = f"eepnet.{k}", str(v)
    try:
        m, n = rewrite_resize(m)
        print(f"upsampling: {n} bilinear x2 Resize nodes rewritten for tract")
    except NotBilinearX2 as e:
        print(f"upsampling: kept as Resize ({e})")
    onnx.checker.check_model(m)
    onnx.save(m, str(tmp))
    check_onnxruntime(net, tmp, cam, refl)
    os.replace(tmp, out)


def check_onnxruntime(net, path, cam, refl, tol=1e-4):
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    oc, orf = sess.run(None, {"camera": cam.numpy(), "reflectance": refl.numpy()})
    with torch.no_grad():
        tc, tr = net(cam, refl)
    d = max(np.abs(oc - tc.numpy()).max(), np.abs(orf - tr.numpy()).max())
    if not d < tol:
        raise SystemExit(f"onnxruntime differs from PyTorch by {d:.2e} (> {tol})")
    print(f"onnxruntime parity: max |diff| {d:.2e}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ckpt", required=True)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    ck, net, matcher = load(a.ckpt)
    cfg = net.cfg
    out = pathlib.Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    export(net, matcher, out, {"config": cfg.name, "dim": cfg.dim, "stride": FeatureNet.STRIDE,
                               "steps": ck["step"], "format": "eepnet-model-1"})
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB, config {cfg.name}, step {ck['step']})")


if __name__ == "__main__":
    main()
