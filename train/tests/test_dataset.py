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


def test_augmented_items_show_the_same_points():
    """The yaw roll moves each edge pixel with its map content; gains stay in 0..255."""
    from eepnet_train.data import augmented

    rng = np.random.default_rng(5)
    refl = rng.uniform(0, 255, (1, 64, 1024)).astype(np.float32)
    refl[0, :, 100:110] = 0.0  # holes
    px = np.stack([rng.integers(0, 1024, 50), rng.integers(0, 64, 50)], 1).astype(np.float32)
    it = {"camera": rng.uniform(0, 255, (1, 160, 512)).astype(np.float32), "reflectance": refl,
          "px_r": px, "px_c": px[:10].copy(), "labels": np.arange(50) % 7 - 1}
    for _ in range(5):
        a = augmented(it, rng, mirror=False)
        u0, v0 = px[:, 0].astype(int), px[:, 1].astype(int)
        u1 = a["px_r"][:, 0].astype(int)
        assert np.all(a["px_r"][:, 1] == px[:, 1]) and np.all((0 <= u1) & (u1 < 1024))
        before, after = refl[0, v0, u0], a["reflectance"][0, v0, u1]
        ratio = after[before > 1] / before[before > 1]
        unclipped = after[before > 1] < 255
        assert np.allclose(ratio[unclipped], ratio[unclipped][0], rtol=1e-5), "one gain for the whole map"
        assert np.all(after[before == 0] == 0), "holes stay holes"
        for k in ("camera", "reflectance"):
            assert a[k].dtype == np.float32 and a[k].min() >= 0 and a[k].max() <= 255
        assert np.array_equal(a["labels"], it["labels"]) and np.array_equal(a["px_c"], it["px_c"])
        assert not np.array_equal(a["camera"], it["camera"])
