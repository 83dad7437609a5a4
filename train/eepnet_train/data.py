"""The shards `eepnet dataset` writes (`host/src/training/trainset.rs` documents every array), in memory.

A training item is one sample with its edge sets subsampled to a fixed size, labels remapped to
the subset. Two ways to subsample (`Shards.item(..., sampling=)`):

- `balanced`: all true pairs up to half the budget, the rest drawn from the unpaired points. Many
  positives per step, but a share of true pairs (about half) far above what inference sees.
- `natural`: both sides drawn uniformly, so the share of true pairs and of distractors (LiDAR edges
  outside the camera's view, most of the 3000) is the one `eepnet register` meets (about 4 %).

- `window`: the LiDAR side is drawn from the edge pixels inside the azimuth window of
  [`WINDOW_COLUMNS`] columns that the camera sees (centred on the circular mean column of the edges
  whose true projection lies in the crop, jittered by up to [`WINDOW_JITTER`] columns, as a learned
  window would be), so the matcher trains on the inputs `eepnet register --window` hands it; the
  camera side is drawn uniformly.

Every item also carries a *view set* (`px_v`, `view`): up to `view_budget` LiDAR edge pixels drawn
uniformly over the whole map with a 0/1 label "its true projection lies in the crop". The view
head (`model.ViewHead`) learns from it which azimuth window the camera sees
(`eepnet_core::frontend::window`).

With `augment=True` an item is also changed in ways that keep every label true (`augmented`): the
reflectance map is rolled by a random number of columns (a yaw rotation of the sweep by a multiple
of 360/W degrees, which the paper's protocol draws anyway), both inputs are mirrored left-right
together with every edge pixel (half the time; the labels pair edge indices, which a mirror leaves
alone), and both inputs get a random gain (and the camera a gamma), as another sensor or exposure
would give.
"""
from __future__ import annotations

import json
import pathlib

import numpy as np
import torch

KEYS = ("camera", "reflectance", "edges_r", "edges_c", "n_r", "n_c", "labels", "proj_r")
#: The geometry a shard also holds (`trainset.rs`), loaded on request (`Shards(..., geometry=True)`):
#: what a simulated prior pose needs to predict each LiDAR edge's pixel (`train/corridor.py`).
GEOMETRY_KEYS = ("points_r", "gt", "intrinsics", "crop_origin")

#: Width of the azimuth window, map columns (90 deg of a 1024-column map; the core's
#: `WindowConfig::KITTI.width`).
WINDOW_COLUMNS = 256
#: Largest shift of the training window's centre from the true one, columns.
WINDOW_JITTER = 24
#: Crop size the view labels are taken against (the core's `CROP_WIDTH x CROP_HEIGHT`).
CROP_W, CROP_H = 512, 160


class Shards:
    """Every shard of one or more dataset directories, concatenated in memory."""

    def __init__(self, dirs: list[str | pathlib.Path], geometry: bool = False):
        keys = KEYS + (GEOMETRY_KEYS if geometry else ())
        parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        self.frames: list[str] = []
        #: `(first, end)` sample indices of each directory, in the order given.
        self.ranges: list[tuple[int, int]] = []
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
                    missing = [k for k in keys if k not in z.files]
                    if missing:
                        raise ValueError(f"{d / shard}: no {', '.join(missing)} (rebuild it with this "
                                         f"`eepnet dataset`)")
                    for k in keys:
                        parts[k].append(z[k])
            first = len(self.frames)
            self.frames += [f"{d.name}/{s['frame']}" for s in m["samples"]]
            self.ranges.append((first, len(self.frames)))
        if not parts["n_r"]:
            raise ValueError(f"no samples in {dirs}")
        self.a = {k: np.concatenate(v) for k, v in parts.items()}

    def __len__(self) -> int:
        return len(self.a["n_r"])

    def draw(self, n: int, rng: np.random.Generator, weights: list[float] | None = None) -> np.ndarray:
        """`n` sample indices: a directory by `weights` (default: by size), then a sample in it."""
        if not weights:
            return rng.integers(0, len(self), n)
        if len(weights) != len(self.ranges):
            raise ValueError(f"{len(weights)} weights for {len(self.ranges)} dataset directories")
        p = np.asarray(weights, np.float64)
        if not (np.all(p >= 0) and p.sum() > 0):
            raise ValueError(f"dataset weights must be non-negative and not all zero: {weights}")
        dirs = rng.choice(len(p), size=n, p=p / p.sum())
        return np.array([rng.integers(*self.ranges[d]) for d in dirs])

    def item(self, i: int, budget: int, rng: np.random.Generator, sampling: str = "balanced",
             augment: bool = False, view_budget: int = 512) -> dict[str, np.ndarray]:
        """Sample `i` with at most `budget` edges a side and a view set (see the module doc)."""
        it = self._item(i, budget, rng, sampling)
        it.update(self._view_set(i, view_budget, rng))
        return augmented(it, rng) if augment else it

    def in_view(self, i: int) -> np.ndarray:
        """Per LiDAR edge of sample `i`: does its true projection lie in the crop."""
        nr = int(self.a["n_r"][i])
        p = self.a["proj_r"][i, :nr]
        with np.errstate(invalid="ignore"):
            return (np.isfinite(p).all(1) & (p[:, 0] >= -0.5) & (p[:, 0] < CROP_W - 0.5)
                    & (p[:, 1] >= -0.5) & (p[:, 1] < CROP_H - 0.5))

    def _view_set(self, i: int, view_budget: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        nr = int(self.a["n_r"][i])
        sel = rng.permutation(nr)[:view_budget]
        return {"px_v": self.a["edges_r"][i, sel].astype(np.float32),
                "view": self.in_view(i)[sel].astype(np.float32)}

    def true_window_centre(self, i: int) -> float | None:
        """Circular mean column of the edges the camera sees (None when it sees none)."""
        w = self.a["reflectance"].shape[-1]
        cols = self.a["edges_r"][i, : int(self.a["n_r"][i]), 0][self.in_view(i)].astype(np.float64)
        if len(cols) == 0:
            return None
        ang = cols * (2 * np.pi / w)
        return float(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean()) % (2 * np.pi) * w / (2 * np.pi))

    def _item(self, i: int, budget: int, rng: np.random.Generator, sampling: str) -> dict[str, np.ndarray]:
        a = self.a
        nr, nc = int(a["n_r"][i]), int(a["n_c"][i])
        lab = a["labels"][i, :nr]
        if sampling == "natural":
            return self._natural(i, nr, nc, lab, budget, rng)
        if sampling == "window":
            return self._window(i, nr, nc, lab, budget, rng)
        if sampling != "balanced":
            raise ValueError(f"unknown sampling {sampling!r} (balanced, natural or window)")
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

    def _window(self, i, nr, nc, lab, budget, rng):
        centre = self.true_window_centre(i)
        if centre is None:
            return self._natural(i, nr, nc, lab, budget, rng)
        w = self.a["reflectance"].shape[-1]
        start = centre - WINDOW_COLUMNS / 2 + rng.uniform(-WINDOW_JITTER, WINDOW_JITTER)
        cols = self.a["edges_r"][i, :nr, 0].astype(np.float64)
        inside = np.flatnonzero((cols - start) % w < WINDOW_COLUMNS)
        return self._natural(i, nr, nc, lab, budget, rng, r_pool=inside)

    def _natural(self, i, nr, nc, lab, budget, rng, r_pool=None):
        a = self.a
        r_sel = rng.permutation(nr if r_pool is None else r_pool)[:budget]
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


def augmented(it: dict[str, np.ndarray], rng: np.random.Generator,
              mirror: bool = True) -> dict[str, np.ndarray]:
    """A copy of item `it` under a label-preserving change (module doc).

    Mirror (with `mirror`, half the time): both inputs flipped left-right, every edge pixel
    `u -> W - 1 - u` on its own image; the labels pair indices, which the flip leaves alone.
    Yaw: the map's columns are rolled by `k` in [0, W), and each reflectance edge pixel `(u, v)`
    moves to `((u + k) mod W, v)`, so it still shows the same point and keeps its camera partner.
    (The front end's edges are not circular, so the seam of the original map, now at column `k`,
    is the one place the rolled map differs from a projection of the rotated sweep.)
    Photometric: camera `255 (x / 255)^gamma * g_c`, gamma in [0.8, 1.25], `g_c` in [0.7, 1.3];
    reflectance `x * g_r`, `g_r` in [0.8, 1.25]; both clipped to 0..255 (holes stay 0).
    """
    w = it["reflectance"].shape[-1]
    k = int(rng.integers(0, w))
    px_r, px_c = it["px_r"].copy(), it["px_c"].copy()
    px_v = it["px_v"].copy() if "px_v" in it else np.zeros((0, 2), np.float32)
    refl, cam = it["reflectance"], it["camera"]
    if mirror and rng.random() < 0.5:
        refl, cam = refl[..., ::-1], cam[..., ::-1]
        for px, width in ((px_r, w), (px_v, w), (px_c, cam.shape[-1])):
            px[:, 0] = width - 1 - px[:, 0]
    for px in (px_r, px_v):
        px[:, 0] = (px[:, 0] + k) % w
    refl = np.roll(refl, k, axis=-1) * np.float32(rng.uniform(0.8, 1.25))
    gamma, g_c = rng.uniform(0.8, 1.25), rng.uniform(0.7, 1.3)
    cam = 255.0 * (np.clip(cam, 0, 255) / 255.0) ** gamma * g_c
    return {
        **it,
        "camera": np.ascontiguousarray(np.clip(cam, 0, 255), dtype=np.float32),
        "reflectance": np.ascontiguousarray(np.clip(refl, 0, 255), dtype=np.float32),
        "px_r": px_r,
        "px_c": px_c,
        **({"px_v": px_v} if "px_v" in it else {}),
    }


def collate(items: list[dict[str, np.ndarray]], budget: int) -> dict[str, torch.Tensor]:
    """Stacks items, padding each edge set to its longest in the batch (at most `budget`) with
    masks: a side drawn from a small pool (the window's LiDAR edges) costs no padded rows."""
    b = len(items)
    out = {
        "camera": torch.from_numpy(np.stack([x["camera"] for x in items])),
        "reflectance": torch.from_numpy(np.stack([x["reflectance"] for x in items])),
    }
    lens = {side: max([1] + [len(x[f"px_{side}"]) for x in items]) for side in ("r", "c")}
    if max(lens.values()) > budget:
        raise ValueError(f"an item has more than the budget of {budget} edge pixels a side")
    for side in ("r", "c"):
        px = torch.zeros(b, lens[side], 2)
        mask = torch.zeros(b, lens[side], dtype=torch.bool)
        for k, x in enumerate(items):
            n = len(x[f"px_{side}"])
            px[k, :n] = torch.from_numpy(x[f"px_{side}"])
            mask[k, :n] = True
        out[f"px_{side}"] = px
        out[f"mask_{side}"] = mask
    nv = max((len(x["px_v"]) for x in items if "px_v" in x), default=0)
    if nv:
        out["px_v"] = torch.zeros(b, nv, 2)
        out["view"] = torch.zeros(b, nv)
        out["mask_v"] = torch.zeros(b, nv, dtype=torch.bool)
        for k, x in enumerate(items):
            n = len(x["px_v"])
            out["px_v"][k, :n] = torch.from_numpy(x["px_v"])
            out["view"][k, :n] = torch.from_numpy(x["view"])
            out["mask_v"][k, :n] = True
    labels = torch.full((b, lens["r"]), -1, dtype=torch.long)
    for k, x in enumerate(items):
        labels[k, : len(x["labels"])] = torch.from_numpy(x["labels"])
    out["labels"] = labels
    return out
