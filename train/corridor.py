#!/usr/bin/env python3
"""Fine-tunes a model for guided matching: the matching layer's loss inside the corridors.

    train/.venv/bin/python train/corridor.py --init models/eepnet-micro-sep-h32.ckpt.pt \\
        --data DS1 [DS2 ...] --val DSV --steps 2000 --out runs/corridor --resume

Issue 24, "training that matches inference". At inference (`eepnet_core::matching::corridor`)
each LiDAR edge pixel is scored only against the camera edge pixels within `--radius` crop
pixels of where the prior pose puts it (at most the 64 nearest), with the score
`S_ij - lambda (d_ij / radius)^2`, then the dual softmax over those candidates (a row's over its
corridor, a column's over the rows whose corridor holds it), the matchabilities, mutual matches.
The network was trained to pick one partner among all camera edges; here it learns to pick it
among its corridor's neighbours, the hard local negatives.

The prior pose of each training item is simulated from the shard's ground truth: a rotation
error about the camera's axes (`--prior-deg`, one sigma per axis) and a camera translation
error (`--prior-m`, one sigma per axis), drawn afresh per item, as large as the level prior's
on KITTI (docs/prior.md: about 0.6 deg in pitch and roll, 0.3 m). The labels are the shards'
(the camera edge pixel nearest a LiDAR edge's true projection, within 2 crop pixels).

Loss: `-mean log P` over the labelled LiDAR edges whose partner is among their candidates, with
`log P` the corridor's dual softmax plus both log-matchabilities (what the core computes), and
the binary cross-entropy of the matchabilities as in `train/train.py` (the reflectance side's is
what the azimuth window reads when a model has no view head), over a uniform draw of LiDAR edges
and all camera edges. Validation reports the leading indicators of the issue: the share of
labelled LiDAR edges whose partner lies in the corridor, the partner's rank among its
candidates (median, first), and the mutual matches per item with their true share.

Checkpoints (`ckpt.pt`: `train/export.py --ckpt` takes it) are written atomically every
`--ckpt-every` steps and at the end; `--resume` continues; `log.jsonl` and `loss.png` beside them.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from eepnet_train.data import CROP_H, CROP_W, Shards, augmented  # noqa: E402
from eepnet_train.model import FeatureNet, MatchingLayer, sample_descriptors  # noqa: E402
import export  # noqa: E402
from train import cpu_run, save_atomic  # noqa: E402

#: `PriorConfig::LEVEL.corridor_px`, crop pixels.
RADIUS_PX = 12.0
#: `PriorConfig::LEVEL.corridor_distance_weight`.
DISTANCE_WEIGHT = 4.0
#: `matching::corridor::MAX_CANDIDATES`: the most candidates a row takes, nearest first.
MAX_CANDIDATES = 64
#: `PriorConfig::LEVEL.corridor_rows`: the most rows one run matches.
ROWS = 640
NEG = -1e4


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--init", required=True, help="checkpoint to start from (train.py, distill.py or this script's)")
    p.add_argument("--data", nargs="+", required=True, help="dataset directories (eepnet dataset --out)")
    p.add_argument("--val", nargs="*", default=[], help="held-out dataset directories (the leading indicators)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--warmup", type=int, default=50, help="steps of linear warm-up, then a cosine to 0 at --steps")
    p.add_argument("--radius", type=float, default=RADIUS_PX, help="corridor radius, crop pixels")
    p.add_argument("--distance-weight", type=float, default=DISTANCE_WEIGHT)
    p.add_argument("--prior-deg", type=float, default=0.7, help="simulated prior's rotation error, one sigma per axis")
    p.add_argument("--prior-m", type=float, default=0.2, help="simulated prior's translation error, one sigma per axis")
    p.add_argument("--bce-budget", type=int, default=512, help="LiDAR edges a sample for the matchability loss")
    p.add_argument("--augment", action="store_true", help="roll the map in yaw and vary gains (no mirror)")
    p.add_argument("--out", required=True)
    p.add_argument("--resume", action="store_true", help="continue from OUT/ckpt.pt when present")
    p.add_argument("--ckpt-every", type=int, default=50)
    p.add_argument("--val-every", type=int, default=250)
    p.add_argument("--val-items", type=int, default=64, help="held-out items the indicators are measured on")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1: leave the other core free)")
    p.add_argument("--max-minutes", type=float, default=0, help="stop (with a checkpoint) after this long")
    a = p.parse_args(argv)
    checks = (
        (a.steps >= 1, "--steps must be at least 1"),
        (a.batch >= 1, "--batch must be at least 1"),
        (a.lr > 0 and math.isfinite(a.lr), "--lr must be a positive number"),
        (a.warmup >= 0, "--warmup must not be negative"),
        (a.radius > 0 and math.isfinite(a.radius), "--radius must be a positive number of crop pixels"),
        (a.distance_weight >= 0 and math.isfinite(a.distance_weight), "--distance-weight must be >= 0"),
        (a.prior_deg >= 0 and a.prior_m >= 0, "--prior-deg and --prior-m must not be negative"),
        (a.bce_budget >= 1 and a.val_items >= 1, "--bce-budget and --val-items must be at least 1"),
        (a.ckpt_every >= 1 and a.val_every >= 1, "--ckpt-every and --val-every must be at least 1"),
        (pathlib.Path(a.init).is_file(), f"--init {a.init}: no such checkpoint"),
    )
    for ok, why in checks:
        if not ok:
            p.error(why)
    return a


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of rotation vector `w` (radians)."""
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


def predicted_pixels(points, gt, intrinsics, crop_origin, rot_err, t_err) -> np.ndarray:
    """Crop pixels of `points` (N x 3, the perturbed sweep) under the ground truth `gt` (4 x 4)
    disturbed by `rot_err` (rotation vector about the camera's axes, radians) and `t_err`
    (metres, camera frame): `K (Exp(w) (R x + t) + dt)`, then the crop's `((u - 0.5) / 2 - x0,
    (v - 0.5) / 2 - y0)` (`CameraCrop::from_full`). NaN behind the camera."""
    fx, fy, cx, cy = intrinsics
    x = points @ gt[:3, :3].T + gt[:3, 3]
    x = x @ exp_so3(rot_err).T + t_err
    z = x[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(z > 0.1, fx * x[:, 0] / z + cx, np.nan)
        v = np.where(z > 0.1, fy * x[:, 1] / z + cy, np.nan)
    return np.stack([(u - 0.5) / 2 - crop_origin[0], (v - 0.5) / 2 - crop_origin[1]], 1).astype(np.float32)


def corridor_item(sh: Shards, i: int, rng: np.random.Generator, a, augment: bool) -> dict:
    """Sample `i` as guided matching sees it under a simulated prior: the rows (LiDAR edges whose
    predicted pixel is in reach of the crop, at most `ROWS`), their predicted pixels and labels,
    every camera edge, and a uniform draw of LiDAR edges with "has a partner" for the BCE."""
    d = sh.a
    nr, nc = int(d["n_r"][i]), int(d["n_c"][i])
    w = rng.normal(0.0, math.radians(a.prior_deg), 3)
    dt = rng.normal(0.0, a.prior_m, 3)
    pred = predicted_pixels(d["points_r"][i, :nr].astype(np.float64), d["gt"][i], d["intrinsics"][i],
                            d["crop_origin"][i], w, dt)
    r = a.radius
    with np.errstate(invalid="ignore"):
        reach = (np.isfinite(pred).all(1) & (pred[:, 0] > -r) & (pred[:, 0] < CROP_W - 1 + r)
                 & (pred[:, 1] > -r) & (pred[:, 1] < CROP_H - 1 + r))
    rows = rng.permutation(np.flatnonzero(reach))[:ROWS]
    lab = d["labels"][i, :nr]
    bce = rng.permutation(nr)[: a.bce_budget]
    partner_c = np.zeros(nc, np.float32)
    partner_c[lab[lab >= 0]] = 1.0
    it = {
        "camera": d["camera"][i][None],
        "reflectance": d["reflectance"][i][None],
        "px_r": d["edges_r"][i, rows].astype(np.float32),
        "px_c": d["edges_c"][i, :nc].astype(np.float32),
        "px_v": d["edges_r"][i, bce].astype(np.float32),
    }
    if augment:
        it = augmented(it, rng, mirror=False)
    it.update(pred=pred[rows], labels=lab[rows].astype(np.int64),
              has_partner=(lab[bce] >= 0).astype(np.float32), partner_c=partner_c)
    return it


def collate(items: list[dict]) -> dict[str, torch.Tensor]:
    """Stacks items, padding each edge set to its longest in the batch: the rows (`px_r`, with
    their `pred` and `labels`), the camera edges (`px_c`, `partner_c`) and the BCE draw (`px_v`,
    `has_partner`), each with a mask."""
    out = {k: torch.from_numpy(np.stack([x[k] for x in items])) for k in ("camera", "reflectance")}
    # (pixels, mask, per-entry arrays with their dtype and padding)
    sets = (("px_r", "mask_r", (("pred", torch.float32, 0.0), ("labels", torch.long, -1))),
            ("px_c", "mask_c", (("partner_c", torch.float32, 0.0),)),
            ("px_v", "mask_v", (("has_partner", torch.float32, 0.0),)))
    for key, mask, extra in sets:
        n = max([1] + [len(x[key]) for x in items])
        out[key] = padded([x[key] for x in items], n, torch.float32, 0.0)
        out[mask] = padded([np.ones(len(x[key]), bool) for x in items], n, torch.bool, False)
        for name, dtype, fill in extra:
            out[name] = padded([x[name] for x in items], n, dtype, fill)
    return out


def padded(arrays: list[np.ndarray], n: int, dtype, fill) -> torch.Tensor:
    """`arrays` (each `len <= n` along the first axis) stacked into one `B x n x ...` tensor."""
    t = torch.full((len(arrays), n, *arrays[0].shape[1:]), fill, dtype=dtype)
    for k, x in enumerate(arrays):
        t[k, : len(x)] = torch.from_numpy(np.asarray(x)).to(dtype)
    return t


def corridor_scores(matcher: MatchingLayer, d_r, d_c, batch, radius: float, weight: float):
    """`(S', candidates, z_r, z_c)`: the corridor score `S_ij - lambda (d_ij / r)^2` of every row
    against every camera edge (B x R x C) and the candidate mask (within `radius` of the row's
    predicted pixel, the `MAX_CANDIDATES` nearest, both sides real)."""
    s = matcher.dim ** 0.25
    sim = (matcher.proj_r(d_r) / s) @ (matcher.proj_c(d_c) / s).transpose(1, 2)
    diff = batch["pred"][:, :, None, :] - batch["px_c"][:, None, :, :]
    d2 = (diff * diff).sum(-1)
    valid = batch["mask_r"][:, :, None] & batch["mask_c"][:, None, :] & torch.isfinite(d2)
    d2 = torch.where(valid, d2, torch.full_like(d2, 1e12))
    k = min(MAX_CANDIDATES, d2.shape[2])
    kth = torch.topk(d2, k, dim=2, largest=False).values[..., -1:]
    cand = valid & (d2 <= radius * radius) & (d2 <= kth)
    score = sim - weight * d2.clamp_max(1e6) / (radius * radius)
    return score, cand, matcher.z_r(d_r)[..., 0], matcher.z_c(d_c)[..., 0]


def corridor_log_assignment(score, cand, z_r, z_c):
    """`log P` of the corridor's dual softmax plus both log-matchabilities (NEG off the corridor)."""
    sm = score.masked_fill(~cand, NEG)
    logp = F.log_softmax(sm, dim=2) + F.log_softmax(sm, dim=1) + F.logsigmoid(z_r)[:, :, None] + F.logsigmoid(z_c)[:, None, :]
    return logp.masked_fill(~cand, NEG)


def losses(net: FeatureNet, matcher: MatchingLayer, batch, a) -> dict[str, torch.Tensor]:
    dc, dr = net(batch["camera"], batch["reflectance"])
    d_r = sample_descriptors(dr, batch["px_r"], FeatureNet.STRIDE)
    d_c = sample_descriptors(dc, batch["px_c"], FeatureNet.STRIDE)
    score, cand, z_r, z_c = corridor_scores(matcher, d_r, d_c, batch, a.radius, a.distance_weight)
    logp = corridor_log_assignment(score, cand, z_r, z_c)
    lab = batch["labels"]
    b_idx, r_idx = torch.nonzero(lab >= 0, as_tuple=True)
    c_idx = lab[b_idx, r_idx]
    inside = cand[b_idx, r_idx, c_idx]
    b_in, r_in, c_in = b_idx[inside], r_idx[inside], c_idx[inside]
    l_p = -logp[b_in, r_in, c_in].mean() if len(b_in) else logp.sum() * 0
    z_v = matcher.z_r(sample_descriptors(dr, batch["px_v"], FeatureNet.STRIDE))[..., 0]
    bce_r = F.binary_cross_entropy_with_logits(z_v, batch["has_partner"], reduction="none")[batch["mask_v"]].mean()
    bce_c = F.binary_cross_entropy_with_logits(z_c, batch["partner_c"], reduction="none")[batch["mask_c"]].mean()
    out = {"loss": l_p + bce_r + bce_c, "l_p": l_p.detach(), "l_sigma": (bce_r + bce_c).detach()}
    out.update(indicators(score.detach(), cand, logp.detach(), lab, batch["px_c"]))
    return out


@torch.no_grad()
def indicators(score, cand, logp, lab, px_c=None) -> dict[str, torch.Tensor]:
    """The issue's leading indicators on one batch: the share of labelled rows whose partner is a
    candidate, the partner's rank among the candidates by the corridor score (median; share
    first), and the mutual matches of `log P` (per item, and the share whose column is the label).
    With the camera edges' pixels `px_c`, also `near_miss_2px`: of the rows whose best candidate
    is not the partner, the share whose best lies within 2 crop pixels of it (what descriptors of
    stride 4 cannot tell apart)."""
    b_idx, r_idx = torch.nonzero(lab >= 0, as_tuple=True)
    c_idx = lab[b_idx, r_idx]
    inside = cand[b_idx, r_idx, c_idx]
    sm = score.masked_fill(~cand, -1e9)
    true = sm[b_idx, r_idx, c_idx]
    rank = (sm[b_idx, r_idx] > true[:, None]).sum(1)[inside].float()
    near = {}
    if px_c is not None:
        best = sm[b_idx, r_idx].argmax(1)
        wrong = inside & (best != c_idx)
        gap = (px_c[b_idx, best] - px_c[b_idx, c_idx]).norm(dim=1)[wrong]
        near["near_miss_2px"] = (gap <= 2.0).float().mean() if len(gap) else torch.tensor(float("nan"))
    has = cand.any(2)
    j_of_i = logp.argmax(2)
    i_of_j = logp.argmax(1)
    ar = torch.arange(logp.shape[1])[None].expand_as(j_of_i)
    mutual = (torch.gather(i_of_j, 1, j_of_i) == ar) & has
    correct = mutual & (j_of_i == lab)
    n = torch.tensor(float(max(len(b_idx), 1)))
    return {
        "in_corridor": inside.float().sum() / n,
        "rank_median": rank.median() if len(rank) else torch.tensor(float("nan")),
        "rank_first": (rank == 0).float().mean() if len(rank) else torch.tensor(float("nan")),
        "matches": mutual.sum(1).float().mean(),
        "true_share": correct.sum() / mutual.sum().clamp_min(1),
        **near,
    }


def learning_rate(a, step: int) -> float:
    if step < a.warmup:
        return a.lr * (step + 1) / a.warmup
    t = min(1.0, (step - a.warmup) / max(1, a.steps - a.warmup))
    return 0.5 * a.lr * (1 + math.cos(math.pi * t))


@torch.no_grad()
def validate(net, matcher, val: Shards, a) -> dict:
    """Mean loss and indicators over the first `--val-items` held-out items, each with a prior
    drawn from a fixed seed (the same items and priors at every validation)."""
    net.eval()
    rng = np.random.default_rng(4321)
    rows = []
    for i in range(min(len(val), a.val_items)):
        b = collate([corridor_item(val, i, rng, a, augment=False)])
        rows.append({k: float(v) for k, v in losses(net, matcher, b, a).items()})
    net.train()
    return {k: float(np.nanmean([r[k] for r in rows])) for k in rows[0]}


def load(path: str):
    """`(checkpoint, net, matcher, view)`: a checkpoint as `train/export.py` reads it, with the view
    head's tensors (if any) kept under their checkpoint names, to be written back unchanged."""
    ck, net, matcher = export.load(path)
    view = {k: v for k, v in ck["model"].items() if k.startswith("view.")}
    matcher.view = None
    return ck, net, matcher, view


def plot(log: list[dict], path: pathlib.Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = [r for r in log if r["kind"] == "train"]
    va = [r for r in log if r["kind"] == "val"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot([r["step"] for r in tr], [r["l_p"] for r in tr], label="train corridor L_P")
    if va:
        ax[0].plot([r["step"] for r in va], [r["l_p"] for r in va], "o-", label="held-out corridor L_P")
    ax[0].set_xlabel("step"); ax[0].set_ylabel("loss"); ax[0].legend(); ax[0].grid(alpha=0.3)
    for key, style in (("rank_first", "-"), ("true_share", "--")):
        ax[1].plot([r["step"] for r in tr], [r[key] for r in tr], style, label=f"train {key}")
        if va:
            ax[1].plot([r["step"] for r in va], [r[key] for r in va], "o" + style, label=f"held-out {key}")
    ax[1].set_xlabel("step"); ax[1].set_ylabel("share"); ax[1].legend(); ax[1].grid(alpha=0.3)
    fig.suptitle("EEPNet-rs corridor fine-tuning")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv=None):
    a = parse(argv)
    out = cpu_run(a)
    ck_path = out / "ckpt.pt"
    resume = a.resume and ck_path.exists()
    ck, net, matcher, view = load(str(ck_path) if resume else a.init)
    train = Shards(a.data, geometry=True)
    val = Shards(a.val, geometry=True) if a.val else None
    opt = torch.optim.Adam(list(net.parameters()) + list(matcher.parameters()), lr=a.lr)
    step, log, elapsed0 = 0, [], 0.0
    if resume:
        opt.load_state_dict(ck["opt"])
        step, log, elapsed0 = ck["step"], ck["log"], ck.get("elapsed_s", 0.0)
        print(f"resumed {ck_path} at step {step}", flush=True)
    else:
        print(f"starting from {a.init} ({ck['config']}, step {ck['step']})", flush=True)
    config = ck["config"]
    print(f"{config}: {len(train)} training samples; batch {a.batch}; corridor {a.radius} px, "
          f"lambda {a.distance_weight}; prior {a.prior_deg} deg, {a.prior_m} m", flush=True)
    if val is not None and step == 0:
        v = validate(net, matcher, val, a)
        log.append({"kind": "val", "step": 0, "time_s": 0.0, **v})
        print("  val (start): " + " ".join(f"{k} {x:.3f}" for k, x in v.items()), flush=True)
    rng = np.random.default_rng(a.seed * 1000 + 7919 * step)
    t0 = time.time()
    window: list[dict] = []

    def checkpoint():
        model = {f"net.{k}": v for k, v in net.state_dict().items()}
        model.update({f"matcher.{k}": v for k, v in matcher.state_dict().items()})
        model.update(view)
        save_atomic({"config": config, "model": model, "opt": opt.state_dict(), "step": step, "log": log,
                     "elapsed_s": elapsed0 + time.time() - t0, "init": a.init, "corridor": True}, ck_path)
        with open(out / "log.jsonl", "w") as f:
            for r in log:
                f.write(json.dumps(r) + "\n")
        plot(log, out / "loss.png")

    net.train()
    while step < a.steps:
        idx = train.draw(a.batch, rng)
        batch = collate([corridor_item(train, int(i), rng, a, a.augment) for i in idx])
        for g in opt.param_groups:
            g["lr"] = learning_rate(a, step)
        res = losses(net, matcher, batch, a)
        opt.zero_grad(set_to_none=True)
        res["loss"].backward()
        opt.step()
        step += 1
        window.append({k: float(v.detach()) for k, v in res.items()})
        if step % 10 == 0 or step == a.steps:
            s = {k: float(np.nanmean([r[k] for r in window])) for k in window[0]}
            window = []
            t = elapsed0 + time.time() - t0
            log.append({"kind": "train", "step": step, "time_s": t, **s})
            print(f"step {step}/{a.steps} " + " ".join(f"{k} {x:.3f}" for k, x in s.items()) + f" [{t / 60:.1f} min]",
                  flush=True)
        if val is not None and (step % a.val_every == 0 or step == a.steps):
            v = validate(net, matcher, val, a)
            log.append({"kind": "val", "step": step, "time_s": elapsed0 + time.time() - t0, **v})
            print("  val: " + " ".join(f"{k} {x:.3f}" for k, x in v.items()), flush=True)
        if step % a.ckpt_every == 0:
            checkpoint()
        if a.max_minutes and time.time() - t0 > a.max_minutes * 60:
            print(f"stopping at step {step}: --max-minutes {a.max_minutes} reached", flush=True)
            break
    checkpoint()


if __name__ == "__main__":
    main()
