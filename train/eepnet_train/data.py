"""The shards `eepnet dataset` writes (`host/src/dataset.rs` documents every array), in memory.

A training item is one sample with its edge sets subsampled to a fixed size, labels remapped to
the subset. Two ways to subsample (`Shards.item(..., sampling=)`):

- `balanced`: all true pairs up to half the budget, the rest drawn from the unpaired points. Many
  positives per step, but a share of true pairs (about half) far above what inference sees.
- `natural`: both sides drawn uniformly, so the share of true pairs and of distractors (LiDAR edges
  outside the camera's view, most of the 3000) is the one `eepnet register` meets (about 4 %).

With `augment=True` an item is also changed in ways that keep every label true (`augmented`): the
reflectance map is rolled by a random number of columns (a yaw rotation of the sweep by a multiple
of 360/W degrees, which the paper's protocol draws anyway), and both inputs get a random gain (and
the camera a gamma), as another sensor or exposure would give.
"""
from __future__ import annotations

import json
import pathlib

import numpy as np
import torch

KEYS = ("camera", "reflectance", "edges_r", "edges_c", "n_r", "n_c", "labels")


class Shards:
    """Every shard of one or more dataset directories, concatenated in memory."""

    def __init__(self, dirs: list[str | pathlib.Path]):
        parts: dict[str, list[np.ndarray]] = {k: [] for k in KEYS}
        self.frames: list[str] = []
        for d in dirs:
            d = pathlib.Path(d)
            man = d / "manifest.json"
            if not man.exists():
                raise FileNotFoundError(f"{man}: not a dataset (run `eepnet dataset` first)")
            m = json.loads(man.read_text())
            if m.get("format") != "eepnet-dataset-1":
                raise ValueError(f"{man}: unknown format {m.get('format')!r}")
            for shard in m["shards"]:
                with np.load(d / shard) as z:
                    for k in KEYS:
                        parts[k].append(z[k])
            self.frames += [f"{d.name}/{s['frame']}" for s in m["samples"]]
        if not parts["n_r"]:
            raise ValueError(f"no samples in {dirs}")
        self.a = {k: np.concatenate(v) for k, v in parts.items()}

    def __len__(self) -> int:
        return len(self.a["n_r"])

    def item(self, i: int, budget: int, rng: np.random.Generator, sampling: str = "balanced",
             augment: bool = False) -> dict[str, np.ndarray]:
        """Sample `i` with at most `budget` edges a side (see the module doc)."""
        it = self._item(i, budget, rng, sampling)
        return augmented(it, rng) if augment else it

    def _item(self, i: int, budget: int, rng: np.random.Generator, sampling: str) -> dict[str, np.ndarray]:
        a = self.a
        nr, nc = int(a["n_r"][i]), int(a["n_c"][i])
        lab = a["labels"][i, :nr]
        if sampling == "natural":
            return self._natural(i, nr, nc, lab, budget, rng)
        if sampling != "balanced":
            raise ValueError(f"unknown sampling {sampling!r} (balanced or natural)")
        pos = np.flatnonzero(lab >= 0)
        neg = np.flatnonzero(lab < 0)
        pos = rng.permutation(pos)[: budget // 2]
        neg = rng.permutation(neg)[: budget - len(pos)]
        r_sel = np.concatenate([pos, neg])
        need_c = np.unique(lab[pos])
        rest_c = np.setdiff1d(np.arange(nc), need_c, assume_unique=True)
        c_sel = np.concatenate([need_c, rng.permutation(rest_c)[: max(0, budget - len(need_c))]])
        remap = np.full(nc, -1, np.int64)
        remap[c_sel] = np.arange(len(c_sel))
        labels = np.full(len(r_sel), -1, np.int64)
        labels[: len(pos)] = remap[lab[pos]]
        return {
            "camera": a["camera"][i][None],
            "reflectance": a["reflectance"][i][None],
            "px_r": a["edges_r"][i, r_sel].astype(np.float32),
            "px_c": a["edges_c"][i, c_sel].astype(np.float32),
            "labels": labels,
        }

    def _natural(self, i, nr, nc, lab, budget, rng):
        a = self.a
        r_sel = rng.permutation(nr)[:budget]
        c_sel = rng.permutation(nc)[:budget]
        remap = np.full(nc, -1, np.int64)
        remap[c_sel] = np.arange(len(c_sel))
        lab_r = lab[r_sel]
        labels = np.where(lab_r >= 0, remap[np.maximum(lab_r, 0)], -1)
        return {
            "camera": a["camera"][i][None],
            "reflectance": a["reflectance"][i][None],
            "px_r": a["edges_r"][i, r_sel].astype(np.float32),
            "px_c": a["edges_c"][i, c_sel].astype(np.float32),
            "labels": labels.astype(np.int64),
        }


def augmented(it: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A copy of item `it` under a label-preserving change (module doc).

    Yaw: the map's columns are rolled by `k` in [0, W), and each reflectance edge pixel `(u, v)`
    moves to `((u + k) mod W, v)`, so it still shows the same point and keeps its camera partner.
    (The front end's edges are not circular, so the seam of the original map, now at column `k`,
    is the one place the rolled map differs from a projection of the rotated sweep.)
    Photometric: camera `255 (x / 255)^gamma * g_c`, gamma in [0.8, 1.25], `g_c` in [0.7, 1.3];
    reflectance `x * g_r`, `g_r` in [0.8, 1.25]; both clipped to 0..255 (holes stay 0).
    """
    w = it["reflectance"].shape[-1]
    k = int(rng.integers(0, w))
    px_r = it["px_r"].copy()
    px_r[:, 0] = (px_r[:, 0] + k) % w
    refl = np.roll(it["reflectance"], k, axis=-1) * np.float32(rng.uniform(0.8, 1.25))
    gamma, g_c = rng.uniform(0.8, 1.25), rng.uniform(0.7, 1.3)
    cam = 255.0 * (np.clip(it["camera"], 0, 255) / 255.0) ** gamma * g_c
    return {
        **it,
        "camera": np.clip(cam, 0, 255).astype(np.float32),
        "reflectance": np.clip(refl, 0, 255).astype(np.float32),
        "px_r": px_r,
    }


def collate(items: list[dict[str, np.ndarray]], budget: int) -> dict[str, torch.Tensor]:
    """Stacks items, padding edge sets to `budget` with masks."""
    b = len(items)
    out = {
        "camera": torch.from_numpy(np.stack([x["camera"] for x in items])),
        "reflectance": torch.from_numpy(np.stack([x["reflectance"] for x in items])),
    }
    for side in ("r", "c"):
        px = torch.zeros(b, budget, 2)
        mask = torch.zeros(b, budget, dtype=torch.bool)
        for k, x in enumerate(items):
            n = len(x[f"px_{side}"])
            px[k, :n] = torch.from_numpy(x[f"px_{side}"])
            mask[k, :n] = True
        out[f"px_{side}"] = px
        out[f"mask_{side}"] = mask
    labels = torch.full((b, budget), -1, dtype=torch.long)
    for k, x in enumerate(items):
        labels[k, : len(x["labels"])] = torch.from_numpy(x["labels"])
    out["labels"] = labels
    return out
