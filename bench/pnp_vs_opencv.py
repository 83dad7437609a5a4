#!/usr/bin/env python3
"""EPnP + RANSAC: eepnet-core against OpenCV on identical correspondence sets.

Generates sets like the matches EEPNet feeds to RANSAC (3000 candidate matches, 20 to 70 %
inliers, 1 px Gaussian noise on inliers, outliers uniform over the image, depths 2 to 80 m,
KITTI P2 intrinsics, any yaw and up to 10 m offsets, all seeded), writes them to one EPNPSET1
file, and solves every set with

  opencv        cv2.solvePnPRansac(SOLVEPNP_EPNP, reprojectionError=6.5, iterationsCount=100)
                (the EEPNet authors' call)
  opencv+LM     the same with iterationsCount=1000, then cv2.solvePnPRefineLM on the inliers
  ours@100      eepnet-core RANSAC with the same cap (100) and threshold (6.5 px), LM included
  ours          eepnet-core with its defaults (6 px, cap 2000, confidence 0.99, LM refinement)

Everything runs on one core (cv2.setNumThreads(1); ours is single-threaded). Ours is timed
inside the `eepnet` process around the solver call only; OpenCV around its Python call. Each
time is the median of --repeats runs of the same set. Success follows the paper's Acc rule
(RRE < 5 deg and RTE < 2 m), a failed solve counts as a failure.

The last line is one JSON object: ours_median_ms / opencv_median_ms compare equal iterations
(ours@100 vs opencv), ours_success_rate is ours with defaults, opencv_success_rate the authors'
call, over all inlier ratios together; per-method and per-ratio figures follow.

Run:  bench/run pnp_vs_opencv
"""
import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


import cv2
import numpy as np
from common import eepnet_binary

K = np.array([[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1.0]])
W, H = 1242.0, 375.0


def rotvec_to_matrix(v):
    m, _ = cv2.Rodrigues(np.asarray(v, dtype=np.float64).reshape(3, 1))
    return m


def make_set(rng, n, inlier_ratio, noise_px):
    rot = rotvec_to_matrix([rng.uniform(-0.2, 0.2), rng.uniform(-np.pi, np.pi), rng.uniform(-0.2, 0.2)])
    t = np.array([rng.uniform(-10, 10), rng.uniform(-2, 2), rng.uniform(-10, 10)])
    u = rng.uniform(0, W, n)
    v = rng.uniform(0, H, n)
    z = rng.uniform(2.0, 80.0, n)
    pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pw = (pc - t) @ rot  # R^T (pc - t)
    inl = rng.uniform(0, 1, n) < inlier_ratio
    px = np.stack([u, v], axis=1) + noise_px * rng.standard_normal((n, 2))
    out = ~inl
    px[out, 0] = rng.uniform(0, W, out.sum())
    px[out, 1] = rng.uniform(0, H, out.sum())
    return rot, t, pw, px


def write_sets(path, sets):
    with open(path, "wb") as f:
        f.write(b"EPNPSET1")
        f.write(struct.pack("<I", len(sets)))
        for rot, t, pw, px, _ in sets:
            f.write(struct.pack("<I", len(pw)))
            f.write(struct.pack("<4d", K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
            gt = np.hstack([rot, t.reshape(3, 1)]).reshape(-1)
            f.write(struct.pack("<12d", *gt))
            f.write(np.hstack([pw, px]).astype("<f8").tobytes())


def errors(rot_gt, t_gt, rot, t):
    """RTE (m), RRE (sum of |static xyz Euler angles| of R_gt^T R, deg), as eepnet-core."""
    d = rot_gt.T @ rot
    sb = np.clip(-d[2, 0], -1, 1)
    a = np.arctan2(d[2, 1], d[2, 2])
    b = np.arcsin(sb)
    c = np.arctan2(d[1, 0], d[0, 0])
    return float(np.linalg.norm(t_gt - t)), float(np.degrees(abs(a) + abs(b) + abs(c)))


def run_opencv(pw, px, iterations, refine, repeats):
    times = []
    result = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            pw, px, K, None, flags=cv2.SOLVEPNP_EPNP, reprojectionError=6.5,
            iterationsCount=iterations, confidence=0.99)
        if ok and refine and inl is not None and len(inl) >= 6:
            idx = inl.reshape(-1)
            rvec, tvec = cv2.solvePnPRefineLM(pw[idx], px[idx], K, None, rvec, tvec)
        times.append((time.perf_counter() - t0) * 1e3)
        result = (ok, rvec, tvec)
    ok, rvec, tvec = result
    if not ok:
        return {"ms": float(np.median(times)), "ok": False, "accurate": False}
    return {"ms": float(np.median(times)), "ok": True, "rot": rotvec_to_matrix(rvec), "t": tvec.reshape(3)}


def run_ours(binary, path, extra, repeats):
    cmd = [binary, "pnp-bench", "--sets", path, "--repeats", str(repeats)] + extra
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])["results"]


def summarise(rows):
    ms = [r["ms"] for r in rows]
    acc = [bool(r.get("accurate")) for r in rows]
    ok = [r for r in rows if r.get("ok")]
    return {
        "median_ms": float(np.median(ms)),
        "success_rate": float(np.mean(acc)),
        "median_rre_deg": float(np.median([r["rre_deg"] for r in ok])) if ok else float("nan"),
        "median_rte_m": float(np.median([r["rte_m"] for r in ok])) if ok else float("nan"),
        "cases": len(rows),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--sets-per-ratio", type=int, default=20)
    ap.add_argument("--matches", type=int, default=3000)
    ap.add_argument("--ratios", default="0.2,0.3,0.4,0.5,0.6,0.7")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    binary = eepnet_binary()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    ratios = [float(r) for r in args.ratios.split(",")]
    sets = []
    for ratio in ratios:
        for _ in range(args.sets_per_ratio):
            rot, t, pw, px = make_set(rng, args.matches, ratio, 1.0)
            sets.append((rot, t, pw, px, ratio))
    print(f"seed {args.seed}: {len(sets)} sets of {args.matches} matches, ratios {ratios}, "
          f"OpenCV {cv2.__version__}, one thread", file=sys.stderr)

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "sets.bin")
        write_sets(path, sets)
        methods = {
            "ours@100": run_ours(binary, path, ["--max-iterations", "100", "--threshold-px", "6.5"], args.repeats),
            "ours": run_ours(binary, path, [], args.repeats),
        }
    for name, iters, refine in [("opencv", 100, False), ("opencv+LM", 1000, True)]:
        rows = []
        for rot, t, pw, px, _ in sets:
            r = run_opencv(pw, px, iters, refine, args.repeats)
            if r["ok"]:
                rte, rre = errors(rot, t, r.pop("rot"), r.pop("t"))
                r.update(rte_m=rte, rre_deg=rre, accurate=bool(rre < 5 and rte < 2))
            rows.append(r)
        methods[name] = rows

    order = ["opencv", "opencv+LM", "ours@100", "ours"]
    header = f"{'inliers':>8} | " + " | ".join(f"{m:^32}" for m in order)
    print(header)
    print(f"{'':>8} | " + " | ".join(f"{'ms':>7} {'RRE deg':>8} {'RTE m':>7} {'Acc':>6}" for _ in order))
    by_ratio = {}
    for ratio in ratios:
        idx = [i for i, s in enumerate(sets) if s[4] == ratio]
        cells = []
        by_ratio[str(ratio)] = {}
        for m in order:
            s = summarise([methods[m][i] for i in idx])
            by_ratio[str(ratio)][m] = s
            cells.append(f"{s['median_ms']:7.2f} {s['median_rre_deg']:8.3f} {s['median_rte_m']:7.3f} {100*s['success_rate']:5.1f}%")
        print(f"{int(100*ratio):>7}% | " + " | ".join(cells))
    total = {m: summarise(methods[m]) for m in order}
    cells = [f"{total[m]['median_ms']:7.2f} {total[m]['median_rre_deg']:8.3f} {total[m]['median_rte_m']:7.3f} {100*total[m]['success_rate']:5.1f}%" for m in order]
    print(f"{'all':>8} | " + " | ".join(cells))
    print(f"speed at equal iterations (opencv / ours@100): {total['opencv']['median_ms'] / total['ours@100']['median_ms']:.2f}x")
    print(json.dumps({
        "ours_median_ms": total["ours@100"]["median_ms"],
        "opencv_median_ms": total["opencv"]["median_ms"],
        "ours_success_rate": total["ours"]["success_rate"],
        "opencv_success_rate": total["opencv"]["success_rate"],
        "ours_default_median_ms": total["ours"]["median_ms"],
        "ours_at_100_success_rate": total["ours@100"]["success_rate"],
        "opencv_lm_median_ms": total["opencv+LM"]["median_ms"],
        "opencv_lm_success_rate": total["opencv+LM"]["success_rate"],
        "seed": args.seed,
        "by_ratio": by_ratio,
    }))


if __name__ == "__main__":
    main()
