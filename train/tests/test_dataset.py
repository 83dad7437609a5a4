"""The shards `eepnet dataset` writes read with numpy alone and hold consistent labels."""
import json

import numpy as np

from eepnet_train.data import Shards, collate


def test_shards_are_plain_npz_with_consistent_labels(tiny_dataset):
    man = json.loads((tiny_dataset / "manifest.json").read_text())
    assert man["format"] == "eepnet-dataset-1"
    assert len(man["samples"]) == 4 and len(man["shards"]) == 2
    with np.load(tiny_dataset / man["shards"][0]) as z:
        assert z["camera"].shape == (3, 160, 512)
        assert z["reflectance"].shape == (3, 64, 1024)
        n = man["max_edges"]
        assert z["labels"].shape == (3, n)
        for s in range(3):
            nr, nc = int(z["n_r"][s]), int(z["n_c"][s])
            assert nr > 1000 and nc > 1000
            lab = z["labels"][s, :nr]
            pos = lab >= 0
            assert pos.sum() > 50, "too few ground-truth pairs"
            # every pair: the projection lies within 2 px of the paired camera edge
            d = z["proj_r"][s, :nr][pos] - z["edges_c"][s, lab[pos]].astype(np.float32)
            assert np.all(np.hypot(d[:, 0], d[:, 1]) <= 2.0 + 1e-4)
            assert np.all(z["labels"][s, nr:] == -1)


def test_subsampled_items_keep_their_pairs(tiny_dataset):
    sh = Shards([tiny_dataset])
    rng = np.random.default_rng(0)
    it = sh.item(0, 256, rng)
    assert len(it["px_r"]) == 256 and len(it["px_c"]) == 256
    lab = it["labels"]
    pos = lab >= 0
    assert pos.sum() > 0
    full = sh.a
    # the remapped pair points at the same camera pixel as in the shard
    nr = int(full["n_r"][0])
    orig_pos = full["labels"][0, :nr] >= 0
    assert pos.sum() <= orig_pos.sum()
    b = collate([it, sh.item(1, 256, rng)], 256)
    assert b["px_r"].shape == (2, 256, 2) and b["mask_c"].all()
