"""Shared fixtures: the `eepnet` binary and a tiny dataset built by it from two real frames."""
from __future__ import annotations

import os
import pathlib
import subprocess

import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "train"))
KITTI = ROOT.parent / "shared" / "data" / "kitti"


def eepnet_bin() -> str:
    b = os.environ.get("EEPNET_BIN")
    if not b:
        target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
        b = str(pathlib.Path(target) / "debug" / "eepnet")
    if not pathlib.Path(b).exists():
        pytest.fail(f"eepnet binary not found at {b}: build it (cargo build -p eepnet-host) or set EEPNET_BIN")
    return b


@pytest.fixture(scope="session")
def eepnet() -> str:
    return eepnet_bin()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, eepnet) -> pathlib.Path:
    out = tmp_path_factory.mktemp("ds") / "kitti2"
    subprocess.run(
        [eepnet, "dataset", "--data", str(KITTI), "--out", str(out), "--perturbations", "2",
         "--seed", "5", "--max-frames", "2", "--shard-size", "3"],
        check=True, capture_output=True, text=True,
    )
    return out


def tract_against_pytorch(eepnet: str, onnx_path: pathlib.Path, net, tmp_path: pathlib.Path) -> float:
    """Runs `onnx_path` in tract (`eepnet features`) and `net` in PyTorch on one seeded input
    pair; checks the output shapes and returns the largest difference of the descriptors."""
    import json

    import numpy as np
    import torch

    rng = np.random.default_rng(1)
    cam = (rng.random((160, 512)) * 255).astype(np.float32)
    refl = (rng.random((64, 1024)) * 255 * (rng.random((64, 1024)) < 0.6)).astype(np.float32)
    (tmp_path / "cam.f32").write_bytes(cam.astype("<f4").tobytes())
    (tmp_path / "refl.f32").write_bytes(refl.astype("<f4").tobytes())
    p = subprocess.run([eepnet, "features", "--model", str(onnx_path), "--camera", str(tmp_path / "cam.f32"),
                        "--reflectance", str(tmp_path / "refl.f32"), "--out", str(tmp_path / "o")],
                       check=True, capture_output=True, text=True)
    info = json.loads(p.stdout.strip().splitlines()[-1])
    assert info["camera_shape"] == [40, 128] and info["reflectance_shape"] == [16, 256]
    tc = np.frombuffer((tmp_path / "o.camera.f32").read_bytes(), "<f4").reshape(1, 64, 40, 128)
    tr = np.frombuffer((tmp_path / "o.reflectance.f32").read_bytes(), "<f4").reshape(1, 64, 16, 256)
    with torch.no_grad():
        pc, pr = net(torch.from_numpy(cam)[None, None], torch.from_numpy(refl)[None, None])
    return float(max(np.abs(tc - pc.numpy()).max(), np.abs(tr - pr.numpy()).max()))
