#!/usr/bin/env python3
"""Trains the EEPNet feature extractor and matching layer on `eepnet dataset` shards.

    train/.venv/bin/python train/train.py --data DS1 [DS2 ...] --config tiny --steps 3000 --out runs/tiny

Adam, lr 1e-3, batch 16 (the paper's); checkpoints (`ckpt.pt`, written atomically every
`--ckpt-every` steps and at the end) that `--resume` continues; a loss curve `loss.png` and
`log.jsonl` beside them. Several processes: `torchrun --nproc_per_node N train/train.py ...`
(DDP; gloo on CPU, NCCL on GPUs), the batch is split across them.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time

import numpy as np
import torch
import torch.distributed as dist

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from eepnet_train.data import Shards, collate  # noqa: E402
from eepnet_train.loss import losses, true_partner_ranks, view_loss  # noqa: E402
from eepnet_train.model import (  # noqa: E402
    CONFIGS, FeatureNet, MatchingLayer, ViewHead, is_alike, load_alike, sample_descriptors,
)


class Model(torch.nn.Module):
    """Feature net + matching layer + view head, trained together."""

    def __init__(self, cfg_name: str):
        super().__init__()
        self.net = FeatureNet(CONFIGS[cfg_name])
        self.matcher = MatchingLayer(CONFIGS[cfg_name].dim)
        self.view = ViewHead(CONFIGS[cfg_name].dim)

    def forward(self, batch, ranks: bool = False):
        dc, dr = self.net(batch["camera"], batch["reflectance"])
        d_r = sample_descriptors(dr, batch["px_r"], FeatureNet.STRIDE)
        d_c = sample_descriptors(dc, batch["px_c"], FeatureNet.STRIDE)
        res = losses(self.matcher, d_r, d_c, batch)
        if "px_v" in batch:
            v = self.view(sample_descriptors(dr, batch["px_v"], FeatureNet.STRIDE))
            res["l_view"] = view_loss(v, batch)
            res["loss"] = res["loss"] + res["l_view"]
            res["l_view"] = res["l_view"].detach()
        if ranks:
            res["ranks"] = true_partner_ranks(self.matcher, d_r, d_c, batch)
        return res


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True, help="dataset directories (eepnet dataset --out)")
    p.add_argument("--val", nargs="*", default=[], help="held-out dataset directories")
    p.add_argument("--config", default="tiny", choices=sorted(CONFIGS))
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--budget", type=int, default=768, help="edge pixels a side per sample in training")
    p.add_argument("--data-weights", type=float, nargs="*", default=[],
                   help="share of each --data directory in a batch (default: by size)")
    p.add_argument("--init", default="",
                   help="ALIKE weights (../shared/pretrained/alike/alike-t.pth) to start both "
                        "branches of an alike-* config from; empty: from scratch")
    p.add_argument("--freeze", type=int, default=0,
                   help="alike-* configs: keep the first N encoder blocks of both branches (and their "
                        "batch-norm statistics) as loaded; 2 keeps the two full- and half-resolution ones")
    p.add_argument("--channels-last", action="store_true",
                   help="NHWC memory format (faster convolutions with oneDNN on CPU)")
    p.add_argument("--view-budget", type=int, default=512,
                   help="LiDAR edge pixels a sample for the view head's loss, drawn over the whole map")
    p.add_argument("--sampling", default="balanced", choices=("balanced", "natural", "window"),
                   help="how edge pixels are subsampled (eepnet_train/data.py explains both)")
    p.add_argument("--augment", action="store_true",
                   help="roll the reflectance map (yaw) and vary gains per item (eepnet_train/data.py)")
    p.add_argument("--decay-from", type=int, default=0,
                   help="cosine learning-rate decay from this step to --steps, down to lr/20 (0: constant lr)")
    p.add_argument("--out", required=True)
    p.add_argument("--resume", action="store_true", help="continue from OUT/ckpt.pt when present")
    p.add_argument("--ckpt-every", type=int, default=50)
    p.add_argument("--val-every", type=int, default=200)
    p.add_argument("--val-budget", type=int, default=3000,
                   help="edge pixels a side in validation, drawn naturally (3000: all, as at inference)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch threads per process (0: default)")
    p.add_argument("--max-minutes", type=float, default=0, help="stop (with a checkpoint) after this long")
    return p.parse_args(argv)


def freeze_blocks(model, n: int) -> list:
    """Stops training the first `n` encoder blocks of both branches (module list returned, for
    keeping them in eval mode)."""
    if n <= 0:
        return []
    if not is_alike(model.net.cfg):
        raise SystemExit("--freeze applies to the alike-* configs")
    blocks = [getattr(b, f"block{i + 1}") for b in (model.net.cam, model.net.refl) for i in range(min(n, 4))]
    for m in blocks:
        for p in m.parameters():
            p.requires_grad_(False)
    return blocks


def train_mode(model, frozen: list):
    model.train()
    for m in frozen:
        m.eval()


def cpu_run(a) -> pathlib.Path:
    """The start of a one-process CPU run (`distill.py`, `corridor.py`): `a.threads` torch threads,
    the seed `a.seed`, and the output directory `a.out`, made if missing and returned."""
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def save_atomic(obj, path: pathlib.Path):
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def plot(log: list[dict], path: pathlib.Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = [r for r in log if r["kind"] == "train"]
    va = [r for r in log if r["kind"] == "val"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for key, style in (("loss", "-"), ("l_p", "--"), ("l_sigma", ":")):
        ax[0].plot([r["step"] for r in tr], [r[key] for r in tr], style, label=f"train {key}")
    if va:
        ax[0].plot([r["step"] for r in va], [r["loss"] for r in va], "o-", label="val loss")
    ax[0].set_xlabel("step"); ax[0].set_ylabel("loss"); ax[0].legend(); ax[0].grid(alpha=0.3)
    ax[1].plot([r["step"] for r in tr], [r["precision"] for r in tr], label="train precision")
    ax[1].plot([r["step"] for r in tr], [r["recall"] for r in tr], label="train recall")
    if va:
        ax[1].plot([r["step"] for r in va], [r["precision"] for r in va], "o-", label="val precision")
    ax[1].set_xlabel("step"); ax[1].set_ylabel("share of mutual matches / true pairs"); ax[1].legend()
    ax[1].grid(alpha=0.3)
    fig.suptitle("EEPNet-rs training")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def learning_rate(a, step: int) -> float:
    """Constant `--lr`, then (with `--decay-from`) a cosine to `lr / 20` at `--steps`; a function of
    the step alone, so a resumed run follows the same schedule."""
    if not a.decay_from or step < a.decay_from or a.steps <= a.decay_from:
        return a.lr
    t = min(1.0, (step - a.decay_from) / (a.steps - a.decay_from))
    lo = a.lr / 20
    return lo + 0.5 * (a.lr - lo) * (1 + math.cos(math.pi * t))


def smooth(rows: list[dict]) -> dict:
    keys = [k for k in rows[0] if k not in ("kind", "step", "time_s")]
    return {k: float(np.mean([r[k] for r in rows])) for k in keys}


@torch.no_grad()
def window_error(model, val: Shards, i: int, device) -> float | None:
    """Columns between the view head's window (all of sample `i`'s LiDAR edges, the core's rule:
    the `WINDOW_COLUMNS` circular columns of most summed `sigmoid(v)`) and the true centre."""
    from eepnet_train.data import WINDOW_COLUMNS
    centre = val.true_window_centre(i)
    if centre is None:
        return None
    nr = int(val.a["n_r"][i])
    refl = torch.from_numpy(val.a["reflectance"][i][None, None]).to(device)
    cam = torch.from_numpy(val.a["camera"][i][None, None]).to(device)
    _, dr = model.net(cam, refl)
    px = torch.from_numpy(val.a["edges_r"][i, :nr].astype(np.float32))[None].to(device)
    prob = torch.sigmoid(model.view(sample_descriptors(dr, px, FeatureNet.STRIDE)))[0].cpu().numpy()
    w = val.a["reflectance"].shape[-1]
    mass = np.bincount(val.a["edges_r"][i, :nr, 0].astype(np.int64), weights=prob, minlength=w)
    csum = np.concatenate([[0.0], np.cumsum(np.concatenate([mass, mass]))])
    win = csum[WINDOW_COLUMNS: WINDOW_COLUMNS + w] - csum[:w]
    est = (int(np.argmax(win)) + (WINDOW_COLUMNS - 1) / 2) % w
    d = abs(est - centre) % w
    return float(min(d, w - d))


@torch.no_grad()
def validate(model, val: Shards, budget: int, sampling: str, device) -> dict:
    """Mean loss and match statistics over `val`, one sample at a time; the true partner's rank
    (median and top-100 share) and the view window's error (median, share within 32 columns)."""
    model.eval()
    rng = np.random.default_rng(1234)
    rows, ranks, werr = [], [], []
    for i in range(len(val)):
        b = collate([val.item(i, budget, rng, sampling)], budget)
        b = {k: v.to(device) for k, v in b.items()}
        res = model(b, ranks=True)
        ranks.append(res.pop("ranks").cpu().numpy())
        rows.append({k: float(v) for k, v in res.items()})
        e = window_error(model, val, i, device)
        if e is not None:
            werr.append(e)
    model.train()
    out = smooth(rows)
    r = np.concatenate(ranks) if ranks else np.zeros(0)
    out["rank_median"] = float(np.median(r)) if len(r) else float("nan")
    out["top100"] = float((r < 100).mean()) if len(r) else float("nan")
    out["window_err_median"] = float(np.median(werr)) if werr else float("nan")
    out["window_within32"] = float((np.asarray(werr) <= 32).mean()) if werr else float("nan")
    return out


def main(argv=None):
    a = parse(argv)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0"))) if torch.cuda.is_available() else torch.device("cpu")
    if world > 1:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    train = Shards(a.data)
    val = Shards(a.val) if a.val else None
    model = Model(a.config).to(device)
    if a.init:
        if not is_alike(CONFIGS[a.config]):
            raise SystemExit(f"--init loads ALIKE weights, which only the alike-* configs take, not {a.config!r}")
        n = load_alike(model.net.cam, a.init) + load_alike(model.net.refl, a.init)
        if rank == 0:
            print(f"both branches start from {a.init} ({n} tensors)", flush=True)
    frozen = freeze_blocks(model, a.freeze)
    if a.channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=a.lr)
    step, log, elapsed0 = 0, [], 0.0
    ckpt_path = out / "ckpt.pt"
    if a.resume and ckpt_path.exists():
        ck = torch.load(ckpt_path, map_location=device, weights_only=False)
        if ck["config"] != a.config:
            raise SystemExit(f"{ckpt_path} holds config {ck['config']!r}, not {a.config!r}")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        step, log, elapsed0 = ck["step"], ck["log"], ck.get("elapsed_s", 0.0)
        if rank == 0:
            print(f"resumed {ckpt_path} at step {step}", flush=True)
    ddp = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    per_rank = max(1, a.batch // world)
    rng = np.random.default_rng(a.seed * 1000 + rank + 7919 * step)
    if rank == 0:
        n_par = sum(p.numel() for p in model.parameters())
        print(f"config {a.config}: {n_par / 1e6:.2f} M parameters; {len(train)} training samples; "
              f"{world} process(es) x batch {per_rank} on {device}", flush=True)
    t0 = time.time()
    window = []

    def checkpoint():
        if rank != 0:
            return
        save_atomic({"config": a.config, "model": model.state_dict(), "opt": opt.state_dict(),
                     "step": step, "log": log, "elapsed_s": elapsed0 + time.time() - t0}, ckpt_path)
        plot(log, out / "loss.png")

    train_mode(model, frozen)
    while step < a.steps:
        idx = train.draw(per_rank, rng, a.data_weights)
        batch = collate([train.item(int(i), a.budget, rng, a.sampling, a.augment, a.view_budget)
                         for i in idx], a.budget)
        for g in opt.param_groups:
            g["lr"] = learning_rate(a, step)
        batch = {k: v.to(device) for k, v in batch.items()}
        if a.channels_last:
            for k in ("camera", "reflectance"):
                batch[k] = batch[k].contiguous(memory_format=torch.channels_last)
        res = ddp(batch)
        opt.zero_grad(set_to_none=True)
        res["loss"].backward()
        opt.step()
        step += 1
        row = {"kind": "train", "step": step, "time_s": elapsed0 + time.time() - t0}
        row.update({k: float(v.detach()) for k, v in res.items()})
        row["lr"] = learning_rate(a, step - 1)
        window.append(row)
        if step % 10 == 0 or step == a.steps:
            s = smooth(window)
            window = []
            log.append({"kind": "train", "step": step, "time_s": row["time_s"], **s})
            if rank == 0:
                print(f"step {step}/{a.steps} loss {s['loss']:.3f} (L_P {s['l_p']:.3f}, L_sigma {s['l_sigma']:.3f}, "
                      f"L_view {s.get('l_view', float('nan')):.3f}) "
                      f"precision {s['precision']:.3f} recall {s['recall']:.3f} matches {s['matches']:.0f} "
                      f"[{row['time_s'] / 60:.1f} min]", flush=True)
        if val is not None and rank == 0 and (step % a.val_every == 0 or step == a.steps):
            v = validate(model, val, a.val_budget, "window" if a.sampling == "window" else "natural", device)
            log.append({"kind": "val", "step": step, "time_s": row["time_s"], **v})
            train_mode(model, frozen)
            print(f"  val: loss {v['loss']:.3f} precision {v['precision']:.3f} recall {v['recall']:.3f} "
                  f"matches {v['matches']:.0f} true matches {v['true_matches']:.1f} "
                  f"rank median {v['rank_median']:.0f} top-100 {v['top100']:.3f} "
                  f"window error median {v['window_err_median']:.0f} cols, within 32 {v['window_within32']:.2f}",
                  flush=True)
        if step % a.ckpt_every == 0:
            checkpoint()
        if a.max_minutes and time.time() - t0 > a.max_minutes * 60:
            if rank == 0:
                print(f"stopping at step {step}: --max-minutes {a.max_minutes} reached", flush=True)
            break
    checkpoint()
    if world > 1:
        dist.destroy_process_group()


if __name__ == "__main__":
    main()
