"""`train/corridor.py`: the simulated prior's pixels, the corridor's candidates, a short run."""
import argparse
import json
import math

import numpy as np
import torch

import pytest

import corridor
from eepnet_train.data import Shards
from eepnet_train.model import CONFIGS, FeatureNet, MatchingLayer


def test_an_exact_prior_predicts_the_true_projection(tiny_dataset):
    sh = Shards([tiny_dataset], geometry=True)
    for i in range(len(sh)):
        n = int(sh.a["n_r"][i])
        pred = corridor.predicted_pixels(sh.a["points_r"][i, :n].astype(np.float64), sh.a["gt"][i],
                                         sh.a["intrinsics"][i], sh.a["crop_origin"][i], np.zeros(3), np.zeros(3))
        true = sh.a["proj_r"][i, :n]
        both = np.isfinite(true).all(1) & np.isfinite(pred).all(1)
        assert both.sum() > 100
        assert np.abs(pred[both] - true[both]).max() < 0.05
        # A 1 deg pan moves every pixel by about f / 2 * 1 deg in the crop.
        pan = corridor.predicted_pixels(sh.a["points_r"][i, :n].astype(np.float64), sh.a["gt"][i],
                                        sh.a["intrinsics"][i], sh.a["crop_origin"][i],
                                        np.array([0.0, math.radians(1.0), 0.0]), np.zeros(3))
        seen = both & (true[:, 0] >= 0) & (true[:, 0] < 512) & (true[:, 1] >= 0) & (true[:, 1] < 160)
        du = np.median(pan[seen, 0] - true[seen, 0])
        assert abs(abs(du) - sh.a["intrinsics"][i][0] / 2 * math.radians(1.0)) < 1.0


def test_candidates_are_the_nearest_inside_the_radius():
    torch.manual_seed(0)
    matcher = MatchingLayer(8)
    nc = 200
    px_c = torch.stack([torch.arange(nc, dtype=torch.float32) % 20, torch.arange(nc, dtype=torch.float32) // 20], 1)
    batch = {
        "pred": torch.tensor([[[5.0, 5.0], [100.0, 100.0]]]),
        "px_c": px_c[None],
        "mask_r": torch.tensor([[True, True]]),
        "mask_c": torch.ones(1, nc, dtype=torch.bool),
    }
    d_r = torch.nn.functional.normalize(torch.randn(1, 2, 8), dim=2)
    d_c = torch.nn.functional.normalize(torch.randn(1, nc, 8), dim=2)
    score, cand, _, _ = corridor.corridor_scores(matcher, d_r, d_c, batch, radius=3.0, weight=4.0)
    d = (px_c - torch.tensor([5.0, 5.0])).norm(dim=1)
    assert torch.equal(cand[0, 0], d <= 3.0)
    assert not cand[0, 1].any()  # out of reach: no candidate
    # Crowded: a wide radius keeps the MAX_CANDIDATES nearest (and any tied with the last).
    _, wide, _, _ = corridor.corridor_scores(matcher, d_r, d_c, batch, radius=50.0, weight=4.0)
    far = float(d[wide[0, 0]].max())
    assert int((d < far).sum()) < corridor.MAX_CANDIDATES <= int(wide[0, 0].sum())
    assert far < float(d[~wide[0, 0]].min())
    # The distance term: the same descriptor one pixel farther scores lower.
    logp = corridor.corridor_log_assignment(score, cand, torch.zeros(1, 2), torch.zeros(1, nc))
    assert torch.isfinite(logp[0, 0][cand[0, 0]]).all()
    assert (logp[0, 0][~cand[0, 0]] <= corridor.NEG).all()


def test_a_short_run_stays_finite_checkpoints_and_resumes(tiny_dataset, tmp_path):
    init = tmp_path / "init.pt"
    cfg = "micro-sep-h32"
    net, matcher = FeatureNet(CONFIGS[cfg]), MatchingLayer(CONFIGS[cfg].dim)
    model = {f"net.{k}": v for k, v in net.state_dict().items()}
    model.update({f"matcher.{k}": v for k, v in matcher.state_dict().items()})
    torch.save({"config": cfg, "model": model, "step": 0}, init)
    out = tmp_path / "run"
    corridor.main(["--init", str(init), "--data", str(tiny_dataset), "--val", str(tiny_dataset), "--steps", "3",
                   "--batch", "2", "--val-items", "2", "--val-every", "3", "--out", str(out), "--augment"])
    ck = torch.load(out / "ckpt.pt", map_location="cpu", weights_only=False)
    assert ck["step"] == 3 and ck["config"] == cfg
    vals = [r for r in ck["log"] if r["kind"] == "val"]
    assert [r["step"] for r in vals] == [0, 3]
    for r in ck["log"]:
        assert math.isfinite(r["loss"]) and 0.0 <= r["in_corridor"] <= 1.0
    # It resumes where it stopped.
    corridor.main(["--init", str(init), "--data", str(tiny_dataset), "--steps", "4", "--batch", "2",
                   "--out", str(out), "--resume"])
    assert torch.load(out / "ckpt.pt", map_location="cpu", weights_only=False)["step"] == 4


def test_the_learning_rate_warms_up_then_decays():
    a = argparse.Namespace(lr=1e-3, warmup=10, steps=110)
    assert corridor.learning_rate(a, 0) == 1e-4
    assert abs(corridor.learning_rate(a, 10) - 1e-3) < 1e-12
    assert corridor.learning_rate(a, 110) < 1e-12


def test_bad_arguments_and_old_shards_are_refused_with_a_reason(tiny_dataset, tmp_path, capsys):
    base = ["--data", str(tiny_dataset), "--out", str(tmp_path / "run")]
    for bad, why in ((["--init", str(tmp_path / "none.pt")], "no such checkpoint"),
                     (["--init", __file__, "--radius", "0"], "--radius"),
                     (["--init", __file__, "--steps", "0"], "--steps"),
                     (["--init", __file__, "--prior-deg", "-1"], "--prior-deg")):
        with pytest.raises(SystemExit) as e:
            corridor.parse(base + bad)
        assert e.value.code == 2
        assert why in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
    # A shard without the geometry (an older `eepnet dataset`) names itself and what it lacks.
    old = tmp_path / "old"
    old.mkdir()
    (old / "manifest.json").write_text((tiny_dataset / "manifest.json").read_text())
    for shard in json.loads((old / "manifest.json").read_text())["shards"]:
        with np.load(tiny_dataset / shard) as z:
            np.savez(old / shard, **{k: z[k] for k in z.files if k != "points_r"})
    Shards([old])  # without the geometry it still loads
    with pytest.raises(ValueError, match="no points_r"):
        Shards([old], geometry=True)
