"""The ALIKE-initialised branch, the view head and the window sampling on real shards."""
import pathlib
import sys

import numpy as np
import torch

HERE = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(HERE))
from eepnet_train.data import WINDOW_COLUMNS, WINDOW_JITTER, Shards, augmented  # noqa: E402
from eepnet_train.model import (  # noqa: E402
    CONFIGS, AlikeBranch, FeatureNet, ResidualFusionHead, load_alike, standardise,
)
import train  # noqa: E402

ALIKE_T = HERE.parents[1] / "shared" / "pretrained" / "alike" / "alike-t.pth"


def test_alike_weights_load_one_to_one_and_the_head_starts_as_identity():
    cfg = CONFIGS["alike-t"]
    b = AlikeBranch(cfg)
    assert load_alike(b, str(ALIKE_T)) == 59  # every tensor of the file
    sd = torch.load(ALIKE_T, weights_only=True)
    assert torch.equal(b.block1.conv1.weight, sd["block1.conv1.weight"].sum(1, keepdim=True))
    assert torch.equal(b.convhead2.weight, sd["convhead2.weight"][:-1])
    assert torch.equal(b.block4.downsample.bias, sd["block4.downsample.bias"])
    head = ResidualFusionHead(cfg)
    d = torch.randn(2, 64, 5, 7)
    out = head(d, torch.randn(2, 64))
    ref = d / d.norm(dim=1, keepdim=True)
    assert torch.allclose(out, ref, atol=1e-5)


def test_standardised_inputs_ignore_gain_and_offset():
    x = torch.rand(1, 1, 16, 32) * 255
    assert torch.allclose(standardise(x), standardise(0.5 * x + 20), atol=1e-4)
    net = FeatureNet(CONFIGS["alike-t"]).eval()
    cam, refl = torch.rand(1, 1, 160, 512) * 200, torch.rand(1, 1, 64, 1024) * 200
    with torch.no_grad():
        a = net(cam, refl)
        b = net(cam * 1.2 + 5, refl * 0.8)
    assert all(torch.allclose(u, v, atol=1e-3) for u, v in zip(a, b))
    assert a[0].shape == (1, 64, 40, 128) and a[1].shape == (1, 64, 16, 256)


def test_window_sampling_keeps_the_view_and_labels(tiny_dataset):
    s = Shards([tiny_dataset])
    rng = np.random.default_rng(0)
    for i in range(len(s)):
        centre = s.true_window_centre(i)
        assert centre is not None
        it = s.item(i, 4000, rng, "window")
        w = s.a["reflectance"].shape[-1]
        # Every LiDAR edge drawn lies within half a window (and the jitter) of the true centre.
        d = np.abs((it["px_r"][:, 0] - centre + w / 2) % w - w / 2)
        assert (d <= WINDOW_COLUMNS / 2 + WINDOW_JITTER + 1).all()
        # Nearly every edge with a true partner is in the window, and they keep their partner.
        nr = int(s.a["n_r"][i])
        assert (it["labels"] >= 0).sum() >= 0.9 * (s.a["labels"][i, :nr] >= 0).sum()
        assert it["view"].mean() > 0.02 and set(np.unique(it["view"])) <= {0.0, 1.0}


def test_augmentation_mirrors_edges_with_their_images(tiny_dataset):
    s = Shards([tiny_dataset])
    it = s.item(0, 512, np.random.default_rng(3), "natural")
    for seed in range(6):
        a = augmented(it, np.random.default_rng(seed))
        w = a["reflectance"].shape[-1]
        assert (a["px_r"][:, 0] >= 0).all() and (a["px_r"][:, 0] < w).all()
        assert (a["px_c"][:, 0] >= 0).all() and (a["px_c"][:, 0] < 512).all()
        assert np.array_equal(a["labels"], it["labels"]) and np.array_equal(a["view"], it["view"])
        # The camera crop at each edge pixel is the one before: the pixel moved with the image
        # (up to the random gain and gamma, which keep the order of intensities).
        before = it["camera"][0][it["px_c"][:, 1].astype(int), it["px_c"][:, 0].astype(int)]
        after = a["camera"][0][a["px_c"][:, 1].astype(int), a["px_c"][:, 0].astype(int)]
        assert np.corrcoef(before, after)[0, 1] > 0.95


def test_alike_training_steps_with_view_loss(tiny_dataset, tmp_path):
    out = tmp_path / "run"
    train.main(["--data", str(tiny_dataset), "--val", str(tiny_dataset), "--config", "alike-t",
                "--init", str(ALIKE_T), "--freeze", "2", "--sampling", "window", "--augment",
                "--batch", "2", "--budget", "96", "--view-budget", "64", "--steps", "2",
                "--val-every", "2", "--val-budget", "256", "--out", str(out), "--threads", "2"])
    ck = torch.load(out / "ckpt.pt", weights_only=False)
    rows = [r for r in ck["log"] if r["kind"] == "train"]
    assert rows and all(np.isfinite(r["l_view"]) for r in rows)
    val = [r for r in ck["log"] if r["kind"] == "val"][-1]
    assert 0 <= val["top100"] <= 1 and np.isfinite(val["rank_median"])
    assert 0 <= val["window_within32"] <= 1
    # Frozen blocks did not move.
    sd = torch.load(ALIKE_T, weights_only=True)
    assert torch.equal(ck["model"]["net.cam.block2.conv1.weight"], sd["block2.conv1.weight"])
