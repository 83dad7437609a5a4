"""Distillation (`train/distill.py`): the loss, a few steps with a resume, the teacher's matching
layer carried over, export of the CPU-shaped student and its parity in tract (`eepnet features`)."""
import json
import pathlib
import sys

import numpy as np
import onnx
import pytest
import torch
from onnx import numpy_helper

HERE = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE))
import distill  # noqa: E402
from conftest import tract_against_pytorch  # noqa: E402
import export  # noqa: E402

TEACHER = HERE.parent / "models" / "eepnet-micro.onnx"


def test_the_match_kl_is_zero_for_the_teachers_descriptors():
    m = distill.MatchingLayer(64).requires_grad_(False)
    for proj in (m.proj_r, m.proj_c):  # peaked scores, as a trained layer gives
        proj.weight.copy_(4.0 * torch.eye(64))
        proj.bias.zero_()
    d_r = torch.nn.functional.normalize(torch.randn(2, 30, 64), dim=2)
    d_c = torch.nn.functional.normalize(torch.randn(2, 40, 64), dim=2)
    assert abs(float(distill.match_kl(m, (d_r, d_c), (d_r, d_c)))) < 1e-5
    other = torch.nn.functional.normalize(torch.randn(2, 40, 64), dim=2)
    assert float(distill.match_kl(m, (d_r, other), (d_r, d_c))) > 1e-3


def test_the_loss_is_zero_for_the_teacher_and_positive_otherwise():
    t = torch.nn.functional.normalize(torch.randn(2, 64, 5, 7), dim=1)
    assert float(distill.cosine_loss(3.0 * t, t, 1)) < 1e-6
    assert float(distill.cosine_loss(-t, t, 1)) > 1.99
    other = torch.nn.functional.normalize(torch.randn(2, 64, 5, 7), dim=1)
    assert 0.5 < float(distill.cosine_loss(other, t, 1)) < 1.5


def test_distil_resume_export_and_tract_parity(tiny_dataset, tmp_path, eepnet):
    out = tmp_path / "run"
    common = ["--teacher", str(TEACHER), "--data", str(tiny_dataset), "--val", str(tiny_dataset),
              "--config", "micro-cpu", "--batch", "2", "--out", str(out), "--ckpt-every", "2",
              "--val-every", "4", "--threads", "1", "--match-weight", "0.5"]
    distill.main(common + ["--steps", "2"])
    assert torch.load(out / "ckpt.pt", weights_only=False)["step"] == 2
    distill.main(common + ["--steps", "4", "--resume"])
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    assert ck["step"] == 4 and ck["config"] == "micro-cpu"
    rows = [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if r["kind"] == "val"] == [2, 4]
    assert all(np.isfinite(r["edge"]) and r["edge"] > 0 for r in rows if r["kind"] == "train")
    assert all(np.isfinite(r["match"]) and r["match"] > 0 for r in rows if r["kind"] == "train")
    assert (out / "loss.png").stat().st_size > 1000

    init = tmp_path / "init"
    distill.main(common[:common.index("--out")] + ["--out", str(init)] + common[common.index("--out") + 2:]
                 + ["--steps", "1", "--init", str(out / "ckpt.pt")])
    ck_init = torch.load(init / "ckpt.pt", weights_only=False)
    assert ck_init["step"] == 1, "--init starts a new run at step 0"

    onnx_path = tmp_path / "student.onnx"
    _, net, matcher = export.load(str(out / "ckpt.pt"))
    export.export(net, matcher, onnx_path, {"config": "micro-cpu", "dim": 64, "stride": 4})
    weights = {}
    for path in (TEACHER, onnx_path):
        init = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(path)).graph.initializer}
        weights[path] = init["eepnet.matching_weights"]
    assert np.array_equal(weights[TEACHER], weights[onnx_path]), "the student must keep the teacher's matching layer"

    d = tract_against_pytorch(eepnet, onnx_path, net, tmp_path)
    assert d < 1e-4, f"tract differs from PyTorch by {d}"


def test_init_matching_warm_starts_another_config_and_tract_runs_it(tiny_dataset, tmp_path, eepnet):
    """`--init-matching` takes the tensors that fit from a micro-cpu run into a micro-sep student
    (depthwise-separable encoder), and tract runs the separable student as PyTorch does."""
    common = ["--teacher", str(TEACHER), "--data", str(tiny_dataset), "--batch", "2", "--threads", "1",
              "--ckpt-every", "1", "--val-every", "100"]
    src = tmp_path / "src"
    distill.main(common + ["--config", "micro-cpu", "--out", str(src), "--steps", "1"])
    dst = tmp_path / "dst"
    args = common + ["--config", "micro-sep", "--out", str(dst), "--steps", "1", "--lr", "1e-30",
                     "--init", str(src / "ckpt.pt")]
    with pytest.raises(SystemExit, match="--init-matching"):
        distill.main(args)  # another config, refused without --init-matching
    with pytest.raises(SystemExit):
        distill.main(common + ["--config", "micro-sep", "--out", str(dst), "--steps", "1", "--init-matching"])
    distill.main(args + ["--init-matching"])
    a = torch.load(src / "ckpt.pt", weights_only=False)["model"]
    b = torch.load(dst / "ckpt.pt", weights_only=False)["model"]
    same = [k for k in b if k in a and a[k].shape == b[k].shape and k.endswith("weight")]
    assert "net.cam.stem.0.weight" in same and "net.refl_head.c3.weight" in same
    assert all(torch.equal(a[k], b[k]) for k in same), "at lr 1e-30 the taken tensors stay the source's"
    assert "net.cam.layers.0.0.d1.weight" in b and "net.cam.layers.0.0.d1.weight" not in a

    onnx_path = tmp_path / "sep.onnx"
    _, net, matcher = export.load(str(dst / "ckpt.pt"))
    export.export(net, matcher, onnx_path, {"config": "micro-sep", "dim": 64, "stride": 4})
    d = tract_against_pytorch(eepnet, onnx_path, net, tmp_path)
    assert d < 1e-4, f"tract differs from PyTorch by {d}"
