#!/usr/bin/env python3
"""Distils a shipped model (the teacher, an ONNX file run by onnxruntime) into a cheaper network.

    train/.venv/bin/python train/distill.py --teacher models/eepnet-micro.onnx \\
        --data DS1 [DS2 ...] --config micro-cpu --steps 4000 --out runs/micro-cpu --resume

The student learns the teacher's dense descriptor maps on the same inputs: per map cell and at
the shards' edge pixels (bilinear, as the core samples them), the loss is `1 - cos` between the
student's and the teacher's unit descriptors. No labels are read, so any input serves: each item
is augmented (the map rolled in yaw, both inputs mirrored, random gains and gamma;
`eepnet_train.data.augmented`) and the teacher sees the same augmented input. The student keeps
the teacher's matching layer, and its view head when it has one, as they are (copied from the
teacher's `eepnet.matching_weights` and `eepnet.view_weights`), so it slots into the pipeline in the
teacher's place; `train/export.py --ckpt OUT/ckpt.pt` exports it.

Checkpoints (`ckpt.pt`, atomic, every `--ckpt-every` steps and at the end) resume with
`--resume`; `log.jsonl` gets a row every 10 steps, `loss.png` is redrawn at each checkpoint.
Validation (`--val`): the mean `1 - cos` (cells and edge pixels) and the matching KL on up to 32
held-out samples, every `--val-every` steps.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time

import numpy as np
import onnx
import torch
from onnx import numpy_helper

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from eepnet_train.data import Shards  # noqa: E402
from eepnet_train.data import augmented  # noqa: E402
from eepnet_train.model import CONFIGS, FeatureNet, MatchingLayer, ViewHead, sample_descriptors  # noqa: E402
from train import cpu_run, save_atomic  # noqa: E402

MATCHING_WEIGHTS = "eepnet.matching_weights"
VIEW_WEIGHTS = "eepnet.view_weights"


def parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--teacher", required=True, help="ONNX model to distil (an `eepnet` model file)")
    p.add_argument("--data", nargs="+", required=True, help="dataset directories (eepnet dataset --out)")
    p.add_argument("--val", nargs="*", default=[], help="held-out dataset directories")
    p.add_argument("--config", default="micro-cpu", choices=sorted(CONFIGS))
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--edge-weight", type=float, default=1.0,
                   help="weight of the loss at edge pixels against the loss over all cells")
    p.add_argument("--match-weight", type=float, default=0.0,
                   help="weight of the matching term: KL of the teacher's row and column softmax of the "
                        "matching layer's scores S between the batch's edge pixels against the student's")
    p.add_argument("--init", default="", help="start the student from this distillation checkpoint's weights")
    p.add_argument("--init-matching", action="store_true",
                   help="with --init from another config: take only the tensors whose name and shape match (a warm start)")
    p.add_argument("--out", required=True)
    p.add_argument("--resume", action="store_true", help="continue from OUT/ckpt.pt when present")
    p.add_argument("--ckpt-every", type=int, default=100)
    p.add_argument("--val-every", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch and onnxruntime threads")
    p.add_argument("--max-minutes", type=float, default=0, help="stop (with a checkpoint) after this long")
    a = p.parse_args(argv)
    if a.init_matching and not a.init:
        p.error("--init-matching needs --init CHECKPOINT")
    if a.steps < 1 or a.batch < 1 or not a.lr > 0 or a.edge_weight < 0 or a.match_weight < 0:
        p.error("--steps and --batch must be at least 1, --lr positive, the weights non-negative")
    return a


class Teacher:
    """The teacher's ONNX file under onnxruntime, and its matching layer and view head."""

    def __init__(self, path: str, threads: int):
        import onnxruntime as ort

        m = onnx.load(path)
        init = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
        if MATCHING_WEIGHTS not in init:
            raise SystemExit(f"{path}: no {MATCHING_WEIGHTS} initializer (not an eepnet model file)")
        self.matching = torch.from_numpy(init[MATCHING_WEIGHTS].astype(np.float32))
        self.view = torch.from_numpy(init[VIEW_WEIGHTS].astype(np.float32)) if VIEW_WEIGHTS in init else None
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.log_severity_level = 3
        self.sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])

    def __call__(self, cam: np.ndarray, refl: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        dc, dr = [], []
        for c, r in zip(cam, refl):
            oc, orf = self.sess.run(None, {"camera": c[None, None], "reflectance": r[None, None]})
            dc.append(oc[0])
            dr.append(orf[0])
        return torch.from_numpy(np.stack(dc)), torch.from_numpy(np.stack(dr))


def batch_of(shards: Shards, idx, rng: np.random.Generator, augment: bool):
    """Inputs (B x 1 x H x W, 0..255) and up to 512 edge pixels a side of samples `idx`."""
    items = [shards.item(int(i), 512, rng, "natural", False, 0) for i in idx]
    # A sample with no edge pixels on a side has nothing to compare there: skip it.
    items = [it for it in items if len(it["px_r"]) and len(it["px_c"])]
    if not items:
        raise ValueError("no sample in the batch has edge pixels on both sides")
    if augment:
        items = [augmented(it, rng) for it in items]
    cam = np.stack([it["camera"].reshape(it["camera"].shape[-2:]) for it in items]).astype(np.float32)
    refl = np.stack([it["reflectance"].reshape(it["reflectance"].shape[-2:]) for it in items]).astype(np.float32)
    n_r = min(len(it["px_r"]) for it in items)
    n_c = min(len(it["px_c"]) for it in items)
    px_r = torch.from_numpy(np.stack([it["px_r"][:n_r] for it in items]).astype(np.float32))
    px_c = torch.from_numpy(np.stack([it["px_c"][:n_c] for it in items]).astype(np.float32))
    return cam, refl, px_r, px_c


def cosine_loss(student: torch.Tensor, teacher: torch.Tensor, dim: int) -> torch.Tensor:
    """Mean `1 - cos` along `dim` (the student renormalised; the teacher's maps are unit)."""
    s = student / student.norm(dim=dim, keepdim=True).clamp_min(1e-12)
    return (1.0 - (s * teacher).sum(dim)).mean()


def match_kl(matcher: MatchingLayer, student: tuple, teacher: tuple) -> torch.Tensor:
    """KL(teacher || student) of the matching layer's softmax over each row and each column of
    `S = m_r m_c^T` (the dual softmax's two factors), averaged over rows and columns: the
    student learns which camera edge the teacher ranks first, not only its descriptors."""
    def scores(d_r, d_c):
        s = matcher.dim ** 0.25
        return (matcher.proj_r(d_r) / s) @ (matcher.proj_c(d_c) / s).transpose(1, 2)

    with torch.no_grad():
        st = scores(*teacher)
    ss = scores(*student)
    kl = 0.0
    for dim in (2, 1):
        pt = torch.log_softmax(st, dim=dim)
        kl = kl + (pt.exp() * (pt - torch.log_softmax(ss, dim=dim))).sum(dim).mean()
    return kl


def losses(net: FeatureNet, teacher: Teacher, batch, matcher: MatchingLayer | None = None) -> dict[str, torch.Tensor]:
    cam, refl, px_r, px_c = batch
    with torch.no_grad():
        tc, tr = teacher(cam, refl)
    sc, sr = net(torch.from_numpy(cam)[:, None], torch.from_numpy(refl)[:, None])
    dense = cosine_loss(sc, tc, 1) + cosine_loss(sr, tr, 1)
    s = FeatureNet.STRIDE
    s_c, t_c = sample_descriptors(sc, px_c, s), sample_descriptors(tc, px_c, s)
    s_r, t_r = sample_descriptors(sr, px_r, s), sample_descriptors(tr, px_r, s)
    out = {"dense": dense, "edge": cosine_loss(s_c, t_c, 2) + cosine_loss(s_r, t_r, 2)}
    if matcher is not None:
        out["match"] = match_kl(matcher, (s_r, s_c), (t_r, t_c))
    return out


def learning_rate(a, step: int) -> float:
    """Linear warm-up over 100 steps, then a cosine to zero at `--steps` (a function of the step
    and `--steps` only, so a run resumed with the same `--steps` follows it)."""
    if step < 100:
        return a.lr * (step + 1) / 100
    return 0.5 * a.lr * (1.0 + math.cos(math.pi * min(1.0, (step - 100) / max(1, a.steps - 100))))


@torch.no_grad()
def validate(net: FeatureNet, teacher: Teacher, val: Shards, matcher: MatchingLayer,
             rng_seed: int = 12345) -> dict[str, float]:
    """The losses against the teacher over up to 32 held-out samples (no augmentation)."""
    net.eval()
    rng = np.random.default_rng(rng_seed)
    idx = np.arange(len(val))[: 32]
    out = {"dense": 0.0, "edge": 0.0, "match": 0.0}
    for k in range(0, len(idx), 8):
        r = losses(net, teacher, batch_of(val, idx[k:k + 8], rng, False), matcher)
        for key in out:
            out[key] += float(r[key]) * len(idx[k:k + 8])
    net.train()
    return {f"val_{k}": v / len(idx) for k, v in out.items()}


def plot(log: list[dict], path: pathlib.Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = [r for r in log if r["kind"] == "train"]
    va = [r for r in log if r["kind"] == "val"]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot([r["step"] for r in tr], [r["edge"] for r in tr], label="train, at edge pixels")
    ax.plot([r["step"] for r in tr], [r["dense"] for r in tr], label="train, every cell", alpha=0.7)
    if va:
        ax.plot([r["step"] for r in va], [r["val_edge"] for r in va], "o-", label="held out, at edge pixels")
    ax.set_xlabel("step")
    ax.set_ylabel("1 - cos (summed over both branches)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    a = parse(argv)
    out = cpu_run(a)
    teacher = Teacher(a.teacher, a.threads)
    train = Shards(a.data)
    val = Shards(a.val) if a.val else None
    cfg = CONFIGS[a.config]
    net = FeatureNet(cfg)
    matcher = MatchingLayer(cfg.dim).requires_grad_(False)
    matcher.load_flat(teacher.matching)
    view = None
    if teacher.view is not None:
        view = ViewHead(cfg.dim)
        with torch.no_grad():
            view.lin.weight.copy_(teacher.view[:-1].reshape(1, -1))
            view.lin.bias.copy_(teacher.view[-1:])
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    step, log, elapsed0 = 0, [], 0.0
    ckpt_path = out / "ckpt.pt"
    if a.resume and ckpt_path.exists():
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ck["config"] != a.config:
            raise SystemExit(f"{ckpt_path} holds config {ck['config']!r}, not {a.config!r}")
        if "opt" not in ck:
            raise SystemExit(f"{ckpt_path} has no optimiser state (a shipped checkpoint): start from it with --init")
        if ck.get("teacher") not in (None, a.teacher):
            raise SystemExit(f"{ckpt_path} was distilled from {ck['teacher']}, not {a.teacher}")
        net.load_state_dict({k[4:]: v for k, v in ck["model"].items() if k.startswith("net.")})
        opt.load_state_dict(ck["opt"])
        step, log, elapsed0 = ck["step"], ck["log"], ck.get("elapsed_s", 0.0)
        print(f"resumed {ckpt_path} at step {step}", flush=True)
    elif a.init:
        ck = torch.load(a.init, map_location="cpu", weights_only=False)
        if ck["config"] != a.config and not a.init_matching:
            raise SystemExit(f"{a.init} holds config {ck['config']!r}, not {a.config!r} (--init-matching takes what fits)")
        weights = {k[4:]: v for k, v in ck["model"].items() if k.startswith("net.")}
        if a.init_matching:
            mine = net.state_dict()
            fit = {k: v for k, v in weights.items() if k in mine and mine[k].shape == v.shape}
            mine.update(fit)
            net.load_state_dict(mine)
            print(f"student starts from {len(fit)} of its {len(mine)} tensors in {a.init} "
                  f"({ck['config']}, step {ck['step']}); the rest as initialised", flush=True)
        else:
            net.load_state_dict(weights)
            print(f"student starts from {a.init} (step {ck['step']})", flush=True)
    print(f"student {a.config}: {sum(p.numel() for p in net.parameters()) / 1e6:.3f} M parameters; "
          f"teacher {a.teacher}; {len(train)} training samples", flush=True)
    rng = np.random.default_rng(a.seed * 1000 + 7919 * step)
    t0 = time.time()

    def checkpoint():
        model = {f"net.{k}": v for k, v in net.state_dict().items()}
        model.update({f"matcher.{k}": v for k, v in matcher.state_dict().items()})
        if view is not None:
            model.update({f"view.{k}": v for k, v in view.state_dict().items()})
        save_atomic({"config": a.config, "model": model, "opt": opt.state_dict(), "step": step, "log": log,
                     "elapsed_s": elapsed0 + time.time() - t0, "teacher": a.teacher, "distilled": True}, ckpt_path)
        with open(out / "log.jsonl", "w") as f:
            for r in log:
                f.write(json.dumps(r) + "\n")
        plot(log, out / "loss.png")

    net.train()
    window = []
    while step < a.steps:
        for g in opt.param_groups:
            g["lr"] = learning_rate(a, step)
        res = losses(net, teacher, batch_of(train, train.draw(a.batch, rng), rng, True),
                     matcher if a.match_weight > 0 else None)
        loss = res["dense"] + a.edge_weight * res["edge"]
        if "match" in res:
            loss = loss + a.match_weight * res["match"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        window.append({k: float(v.detach()) for k, v in res.items()})
        if step % 10 == 0 or step == a.steps:
            row = {"kind": "train", "step": step, "time_s": elapsed0 + time.time() - t0,
                   "lr": learning_rate(a, step - 1), **{k: float(np.mean([w[k] for w in window])) for k in window[0]}}
            window = []
            log.append(row)
            kl = f" match KL {row['match']:.4f}" if "match" in row else ""
            print(f"step {step}/{a.steps} 1-cos: cells {row['dense']:.4f} edges {row['edge']:.4f}{kl} "
                  f"lr {row['lr']:.2e} [{row['time_s'] / 60:.1f} min]", flush=True)
        if val is not None and (step % a.val_every == 0 or step == a.steps):
            v = validate(net, teacher, val, matcher)
            log.append({"kind": "val", "step": step, "time_s": elapsed0 + time.time() - t0, **v})
            print(f"  held out 1-cos: cells {v['val_dense']:.4f} edges {v['val_edge']:.4f}; "
                  f"match KL {v['val_match']:.4f}", flush=True)
        if step % a.ckpt_every == 0:
            checkpoint()
        if a.max_minutes and time.time() - t0 > a.max_minutes * 60:
            print(f"stopping at step {step}: --max-minutes {a.max_minutes} reached", flush=True)
            break
    checkpoint()


if __name__ == "__main__":
    main()
