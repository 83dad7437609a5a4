#!/usr/bin/env python3
"""The EEPNet front end, ours (Rust: the shipped `Registrar::front_end`, one core stage, timed by
`eepnet inspect --iterations`) against the same stages in NumPy + OpenCV + PyWavelets, on the
same real KITTI frame, in one run. The peer's stages are timed one by one; ours is timed whole, as
the core runs it (per-stage times of ours are in `cargo bench -p eepnet-core --bench frontend`).

Stages (both sides): laser ids from point order (azimuth-jump rule), the 64 x 1024 LaserID x
azimuth reflectance map with nearest-wins and its index map, one-level Haar wavelet with hard
threshold 50 (pywt.wavedec2 / pywt.threshold / pywt.waverec2), directional Sobel edges
(cv2.filter2D with Sobel_left and Sobel_right, thresholds 50 and 80) with the same rank-per-8x8-
cell selection of N = 3000, and camera preprocessing (red channel, cv2.resize x0.5 bilinear,
centre crop 160 x 512). Both sides run on one core (cv2.setNumThreads(1); ours is
single-threaded) and time inside their process, excluding file reading and PNG decoding.
Candidate counts of both sides are printed so one can see they compute the same thing.

Usage: bench/run frontend_vs_opencv [--frame 000000] [--iterations 50]
The last line is JSON with ours_ms, peer_ms and ratio (peer / ours).
"""
import argparse
import json
import os
import subprocess
import sys
import time

import cv2
import numpy as np
import pywt
from common import eepnet_binary

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, "..", "shared", "data", "kitti")


def laser_ids(p):
    a = -np.arctan2(p[:, 1], -p[:, 0])
    jump = np.diff(a) < -0.005
    ring = np.concatenate([[0], np.cumsum(jump)])
    rings = int(ring[-1]) + 1
    rho = np.hypot(p[:, 0], p[:, 1])
    tan = np.divide(p[:, 2], rho, out=np.zeros_like(rho), where=rho > 0)
    cnt = np.bincount(ring, minlength=rings)
    mean = np.bincount(ring, weights=tan, minlength=rings) / np.maximum(cnt, 1)
    if rings > 64 or 2 * rings < 64 or not np.all(np.diff(mean[cnt > 0]) < 0):
        raise ValueError("not ring ordered")
    return ring, rings


def project(p, ring, h=64, w=1024):
    yaw = -np.arctan2(p[:, 1], p[:, 0])
    col = np.clip(np.floor(0.5 * (yaw / np.pi + 1.0) * w), 0, w - 1).astype(np.int64)
    r2 = p[:, 0] ** 2 + p[:, 1] ** 2 + p[:, 2] ** 2
    order = np.argsort(-r2, kind="stable")  # far first: the nearest is written last and wins
    pix = ring[order] * w + col[order]
    index = np.full(h * w, -1, np.int64)
    index[pix] = order
    filled = index >= 0
    m = np.zeros(h * w, np.float32)
    m[filled] = p[index[filled], 3] + 1.0 / 255.0
    m *= 255.0 / m.max()
    return m.reshape(h, w), index.reshape(h, w)


def wavelet(m, levels=1, t=50.0):
    coeffs = pywt.wavedec2(m, "haar", level=levels)
    out = [coeffs[0]] + [tuple(pywt.threshold(d, t, "hard") for d in det) for det in coeffs[1:]]
    return np.clip(pywt.waverec2(out, "haar"), 0, 255).astype(np.float32)


K_LEFT = np.array([[1, 0, -1], [2, 0, -2], [1, 0, -1]], np.float32)
K_RIGHT = -K_LEFT


def edges(img, t, valid=None, n=3000, cell=8):
    left = cv2.filter2D(img, cv2.CV_32F, K_LEFT, borderType=cv2.BORDER_CONSTANT)
    right = cv2.filter2D(img, cv2.CV_32F, K_RIGHT, borderType=cv2.BORDER_CONSTANT)
    strength = np.maximum(left, right)
    cand = strength > t
    cand[0, :] = cand[-1, :] = False
    cand[:, 0] = cand[:, -1] = False
    if valid is not None:
        cand &= valid
    v, u = np.nonzero(cand)
    s = strength[v, u]
    h, w = img.shape
    cells = (v // cell) * ((w + cell - 1) // cell) + u // cell
    idx = v * w + u
    order = np.lexsort((idx, -s, cells))  # by cell, then strongest, then lower index
    cs = cells[order]
    start = np.searchsorted(cs, cs, side="left")
    rank = np.arange(len(cs)) - start
    if len(order) <= n:
        pick = order
    else:
        counts = np.bincount(rank)
        cum = np.cumsum(counts)
        full = int(np.searchsorted(cum, n, side="right"))  # ranks < full are taken whole
        before = int(cum[full - 1]) if full > 0 else 0
        whole = order[rank < full]
        part = order[rank == full]
        part = part[np.lexsort((idx[part], -s[part]))][: n - before]
        pick = np.concatenate([whole, part])
    return np.stack([u[pick], v[pick]], 1), int(cand.sum())


def camera(bgr, cw=512, ch=160):
    red = bgr[:, :, 2]
    half = cv2.resize(red, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_LINEAR)
    hh, hw = half.shape
    x0, y0 = (hw - cw) // 2, (hh - ch) // 2
    return half[y0 : y0 + ch, x0 : x0 + cw].astype(np.float32)


def peer(points, bgr):
    t = {}
    t0 = time.perf_counter()
    ring, rings = laser_ids(points)
    t1 = time.perf_counter()
    m, index = project(points, ring)
    t2 = time.perf_counter()
    mf = wavelet(m)
    t3 = time.perf_counter()
    er, cr = edges(mf, 50.0, valid=index >= 0)
    t4 = time.perf_counter()
    cam = camera(bgr)
    t5 = time.perf_counter()
    ec, cc = edges(cam, 80.0)
    t6 = time.perf_counter()
    for k, a, b in [("laser_ids", t0, t1), ("projection", t1, t2), ("wavelet", t2, t3),
                    ("edges_reflectance", t3, t4), ("camera", t4, t5), ("edges_camera", t5, t6)]:
        t[k] = (b - a) * 1e6
    t["total"] = (t6 - t0) * 1e6
    info = {"rings": rings, "fill_rate": float((index >= 0).mean()),
            "edge_candidates_reflectance": cr, "edge_candidates_camera": cc,
            "edges_reflectance": len(er), "edges_camera": len(ec)}
    return t, info


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frame", default="000000")
    ap.add_argument("--iterations", type=int, default=50)
    a = ap.parse_args()
    cv2.setNumThreads(1)
    points = np.fromfile(os.path.join(DATA, "velodyne", a.frame + ".bin"), np.float32).reshape(-1, 4)
    bgr = cv2.imread(os.path.join(DATA, "image_2", a.frame + ".png"), cv2.IMREAD_COLOR)

    out = subprocess.run([eepnet_binary(), "inspect", "--data", DATA, "--frame", a.frame,
                          "--out", "/tmp/eepnet_frontend_bench", "--no-pictures",
                          "--iterations", str(a.iterations)],
                         check=True, capture_output=True, text=True).stdout
    ours = json.loads(out.strip().splitlines()[-1])

    runs = [peer(points, bgr) for _ in range(a.iterations)]
    info = runs[-1][1]
    med = {k: float(np.median([r[0][k] for r in runs])) for k in runs[0][0]}

    print(f"{'stage':<20}{'ours us':>10}{'peer us':>10}")
    for k in med:
        if k != "total":
            print(f"{k:<20}{'':>10}{med[k]:>10.0f}")
    print(f"{'front end (total)':<20}{ours['stage_us']['total']:>10.0f}{med['total']:>10.0f}")
    for k in info:
        print(f"{k:<30} ours {ours[k]!s:>10}   peer {info[k]!s:>10}")
    ours_ms, peer_ms = ours["stage_us"]["total"] / 1e3, med["total"] / 1e3
    print(json.dumps({"frame": a.frame, "iterations": a.iterations, "ours_ms": round(ours_ms, 3),
                      "peer_ms": round(peer_ms, 3), "ratio": round(peer_ms / ours_ms, 2),
                      "ours_stage_us": ours["stage_us"], "peer_stage_us": med}))


if __name__ == "__main__":
    sys.exit(main())
