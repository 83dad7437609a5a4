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
from eepnet_train.loss import losses  # noqa: E402
from eepnet_train.model import CONFIGS, FeatureNet, MatchingLayer, sample_descriptors  # noqa: E402


class Model(torch.nn.Module):
    """Feature net + matching layer, trained together."""

    def __init__(self, cfg_name: str):
        super().__init__()
        self.net = FeatureNet(CONFIGS[cfg_name])
        self.matcher = MatchingLayer(CONFIGS[cfg_name].dim)

    def forward(self, batch):
        dc, dr = self.net(batch["camera"], batch["reflectance"])
        d_r = sample_descriptors(dr, batch["px_r"], FeatureNet.STRIDE)
        d_c = sample_descriptors(dc, batch["px_c"], FeatureNet.STRIDE)
        return losses(self.matcher, d_r, d_c, batch)


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", nargs="+", required=True, help="dataset directories (eepnet dataset --out)")
    p.add_argument("--val", nargs="*", default=[], help="held-out dataset directories")
    p.add_argument("--config", default="tiny", choices=sorted(CONFIGS))
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--budget", type=int, default=768, help="edge pixels a side per sample in training")
    p.add_argument("--sampling", default="balanced", choices=("balanced", "natural"),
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
def validate(model, val: Shards, budget: int, sampling: str, device) -> dict:
    """Mean loss and match statistics over `val`, one sample at a time."""
    model.eval()
    rng = np.random.default_rng(1234)
    rows = []
    for i in range(len(val)):
        b = collate([val.item(i, budget, rng, sampling)], budget)
        b = {k: v.to(device) for k, v in b.items()}
        rows.append({k: float(v) for k, v in model(b).items()})
    model.train()
    return smooth(rows)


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
    opt = torch.optim.Adam(model.parameters(), lr=a.lr)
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

    while step < a.steps:
        idx = rng.integers(0, len(train), per_rank)
        batch = collate([train.item(int(i), a.budget, rng, a.sampling, a.augment) for i in idx], a.budget)
        for g in opt.param_groups:
            g["lr"] = learning_rate(a, step)
        batch = {k: v.to(device) for k, v in batch.items()}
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
                print(f"step {step}/{a.steps} loss {s['loss']:.3f} (L_P {s['l_p']:.3f}, L_sigma {s['l_sigma']:.3f}) "
                      f"precision {s['precision']:.3f} recall {s['recall']:.3f} matches {s['matches']:.0f} "
                      f"[{row['time_s'] / 60:.1f} min]", flush=True)
        if val is not None and rank == 0 and (step % a.val_every == 0 or step == a.steps):
            v = validate(model, val, a.val_budget, "natural", device)
            log.append({"kind": "val", "step": step, "time_s": row["time_s"], **v})
            print(f"  val: loss {v['loss']:.3f} precision {v['precision']:.3f} recall {v['recall']:.3f} "
                  f"matches {v['matches']:.0f} true matches {v['true_matches']:.1f}", flush=True)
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
