"""Smoke test: a few training steps on a handful of samples, resume, export, and parity of the
exported model in onnxruntime and in tract (through `eepnet features`) with PyTorch."""
import os
import pathlib
import subprocess
import sys

import numpy as np
import torch

HERE = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE))
from conftest import tract_against_pytorch  # noqa: E402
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

    d = tract_against_pytorch(eepnet, onnx_path, net, tmp_path)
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
