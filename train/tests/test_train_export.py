"""Smoke test: a few training steps on a handful of samples, resume, export, and parity of the
exported model in onnxruntime and in tract (through `eepnet features`) with PyTorch."""
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import torch

HERE = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE))
import export  # noqa: E402
import train  # noqa: E402


def test_train_resume_export_and_tract_parity(tiny_dataset, tmp_path, eepnet):
    out = tmp_path / "run"
    common = ["--data", str(tiny_dataset), "--config", "micro", "--batch", "2", "--budget", "128",
              "--out", str(out), "--ckpt-every", "2", "--threads", "2"]
    train.main(common + ["--steps", "2"])
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 2
    train.main(common + ["--steps", "4", "--resume"])
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 4 and (out / "loss.png").stat().st_size > 1000
    assert all(np.isfinite(r["loss"]) for r in ck["log"])

    onnx_path = tmp_path / "m.onnx"
    _, net, matcher = export.load(str(out / "ckpt.pt"))
    export.export(net, matcher, onnx_path, {"config": "micro", "dim": 64, "stride": 4})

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
    d = max(np.abs(tc - pc.numpy()).max(), np.abs(tr - pr.numpy()).max())
    assert d < 1e-4, f"tract differs from PyTorch by {d}"


def test_two_process_ddp_on_cpu(tiny_dataset, tmp_path):
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29531",
         str(HERE / "train.py"), "--data", str(tiny_dataset), "--config", "micro", "--batch", "4",
         "--budget", "96", "--steps", "3", "--out", str(out), "--threads", "1"],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    assert "2 process(es) x batch 2" in p.stdout
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 3
