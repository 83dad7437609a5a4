"""The shards `eepnet dataset` writes (`host/src/dataset.rs` documents every array), in memory.

A training item is one sample with its edge sets subsampled to a fixed size, labels remapped to
the subset. Two ways to subsample (`Shards.item(..., sampling=)`):

- `balanced`: all true pairs up to half the budget, the rest drawn from the unpaired points. Many
  positives per step, but a share of true pairs (about half) far above what inference sees.
- `natural`: both sides drawn uniformly, so the share of true pairs and of distractors (LiDAR edges
  outside the camera's view, most of the 3000) is the one `eepnet register` meets (about 4 %).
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

    def item(self, i: int, budget: int, rng: np.random.Generator, sampling: str = "balanced") -> dict[str, np.ndarray]:
        """Sample `i` with at most `budget` edges a side (see the module doc)."""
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
