#!/usr/bin/env python3
"""The core matching layer (through `eepnet match-bench`) against a NumPy dual softmax, same inputs,
same run.

    bench/run matching_vs_numpy [--n 3000] [--dim 64] [--repeats 10]
    bench/run matching_vs_numpy --input FILE     (a real frame's inputs, from
                                                  `eepnet register --dump-matching FILE`)

Both sides get one core: BLAS threads are pinned to 1 before NumPy loads (pass --threads to
change that for NumPy only). NumPy computes LightGlue's assignment on the full N_r x N_c matrix in
float32 (what a user would write: two matmuls, log_softmax on both axes, logsigmoid, argmax);
ours never stores it. Ours runs twice, with the fastest score kernel this CPU has (AVX-512 FMA
where present) and with the core's portable one, and reports GFLOP/s against this core's measured
FMA peak. The script checks that all give the same mutual matches (scores within 1e-4), prints a
table, and as its last line one JSON object with `ours_ms` and `peer_ms`
(minimum over the repeats, each timed inside its own process).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def parse():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=3000, help="N_r = N_c")
    p.add_argument("--n-c", type=int, default=None, help="N_c if different from N_r")
    p.add_argument("--dim", type=int, default=64)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--gain", type=float, default=3.0, help="weight gain (std = gain/sqrt(C))")
    p.add_argument("--threshold", type=float, default=0.0)
    p.add_argument("--threads", type=int, default=1, help="BLAS threads for NumPy")
    p.add_argument("--input", type=Path, default=None,
                   help="inputs from this file (match-bench format, for example a real frame's "
                        "from `eepnet register --dump-matching`) instead of generated ones")
    p.add_argument("--write-input", type=Path, default=None,
                   help="also write the inputs used to this file (for `eepnet match-bench --input` "
                        "or the kernels' match_loop example)")
    return p.parse_args()


args = parse()
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = str(args.threads)
import numpy as np  # noqa: E402  (after the thread pinning)
from common import eepnet_binary  # noqa: E402


def weights_len(c):
    return 2 * (c * c + 2 * c + 1)


def make_inputs(n_r, n_c, c, seed, gain):
    rng = np.random.default_rng(seed)
    amp = gain * np.sqrt(3.0 / c)
    w = (amp * rng.uniform(-1, 1, weights_len(c))).astype(np.float32)
    d_r = rng.uniform(-1, 1, (n_r, c)).astype(np.float32)
    d_r /= np.linalg.norm(d_r, axis=1, keepdims=True)
    d_c = rng.uniform(-1, 1, (n_c, c)).astype(np.float32)
    copies = min(n_c // 2, n_r)
    src = (np.arange(copies) * 7919 + 13) % n_r
    d_c[:copies] = d_r[src] + 0.1 * rng.uniform(-1, 1, (copies, c)).astype(np.float32)
    d_c /= np.linalg.norm(d_c, axis=1, keepdims=True)
    return w, d_r.astype(np.float32), d_c.astype(np.float32)


def read_inputs(path):
    """The match-bench file: u32 n_r, n_c, dim, then f32 weights, d_r, d_c (little endian)."""
    raw = path.read_bytes()
    if len(raw) < 12 or len(raw) % 4:
        sys.exit(f"{path}: {len(raw)} bytes is not a match-bench input")
    n_r, n_c, c = (int(v) for v in np.frombuffer(raw[:12], dtype="<u4"))
    if not 1 <= c <= 1024:
        sys.exit(f"{path}: descriptor width {c} in the header (1 to 1024)")
    f = np.frombuffer(raw[12:], dtype="<f4")
    nw = weights_len(c)
    if f.size != nw + (n_r + n_c) * c:
        sys.exit(f"{path}: {len(raw)} bytes do not fit n_r={n_r} n_c={n_c} dim={c}")
    w = f[:nw].copy()
    d_r = f[nw:nw + n_r * c].reshape(n_r, c).copy()
    d_c = f[nw + n_r * c:].reshape(n_c, c).copy()
    return n_r, n_c, c, w, d_r, d_c


def unpack(w, c):
    """The weight layout of eepnet_core::matching::weights_len."""
    side = c * c + 2 * c + 1
    out = []
    for s in (w[:side], w[side:]):
        out.append((s[: c * c].reshape(c, c), s[c * c : c * c + c], s[c * c + c : c * c + 2 * c],
                    s[c * c + 2 * c]))
    return out


def log_softmax(x, axis):
    m = x.max(axis=axis, keepdims=True)
    return x - (m + np.log(np.exp(x - m).sum(axis=axis, keepdims=True)))


def logsigmoid(z):
    return np.minimum(z, 0) - np.log1p(np.exp(-np.abs(z)))


def numpy_match(w, d_r, d_c, th):
    """LightGlue's MatchAssignment + filter_matches, float32, full matrix."""
    c = d_r.shape[1]
    (wr, br, wzr, bzr), (wc, bc, wzc, bzc) = unpack(w, c)
    scale = np.float32(c ** -0.25)
    m_r = (d_r @ wr.T + br) * scale
    m_c = (d_c @ wc.T + bc) * scale
    s = m_r @ m_c.T
    z_r = d_r @ wzr + bzr
    z_c = d_c @ wzc + bzc
    logp = log_softmax(s, 1) + log_softmax(s, 0) + (logsigmoid(z_r)[:, None] + logsigmoid(z_c)[None, :])
    j = logp.argmax(axis=1)  # first maximum wins, like torch.max
    i = logp.argmax(axis=0)
    rows = np.arange(len(j))
    mutual = i[j] == rows
    score = np.exp(logp[rows, j])
    keep = mutual & (score > th)
    return rows[keep], j[keep], score[keep]


def main():
    if args.input:
        n_r, n_c, c, w, d_r, d_c = read_inputs(args.input)
    else:
        n_r, c = args.n, args.dim
        n_c = args.n_c or args.n
        w, d_r, d_c = make_inputs(n_r, n_c, c, args.seed, args.gain)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "inputs.bin"
        with open(path, "wb") as f:
            f.write(np.array([n_r, n_c, c], dtype="<u4").tobytes())
            f.write(w.astype("<f4").tobytes())
            f.write(d_r.astype("<f4").tobytes())
            f.write(d_c.astype("<f4").tobytes())
        if args.write_input:
            # Whole or not at all: a copy beside the target, then renamed.
            tmp_out = args.write_input.with_name(args.write_input.name + ".tmp")
            tmp_out.write_bytes(path.read_bytes())
            os.replace(tmp_out, args.write_input)
        ours_all = {}
        for kernel in ("best", "portable"):
            cmd = [eepnet_binary(), "match-bench", "--input", str(path), "--repeats",
                   str(args.repeats), "--threshold", str(args.threshold), "--emit-matches",
                   "--kernel", kernel] + (["--peak"] if kernel == "best" else [])
            res = subprocess.run(cmd, capture_output=True, text=True, check=True)
            ours_all[kernel] = json.loads(res.stdout.strip().splitlines()[-1])
    ours = ours_all["best"]
    portable = ours_all["portable"]

    times = []
    for _ in range(max(args.repeats, 1) + 1):
        t = time.perf_counter()
        pr, pc, ps = numpy_match(w, d_r, d_c, args.threshold)
        times.append((time.perf_counter() - t) * 1e3)
    peer_ms = min(times[1:]) if len(times) > 1 else times[0]

    want = {(int(r), int(cc)): float(s) for r, cc, s in zip(pr, pc, ps)}

    def compare(run):
        got = {(r, cc): s for r, cc, s in run["pairs"]}
        worst = max((abs(got[k] - want[k]) for k in set(got) & set(want)), default=0.0)
        return got, set(got) == set(want), worst

    got, same, worst = compare(ours)
    got_p, same_p, worst_p = compare(portable)
    agree = same and worst < 1e-4 and same_p and worst_p < 1e-4
    kernels_same = set(got) == set(got_p)

    flop = 4.0 * n_r * n_c * c
    peak = ours.get("fma_peak_gflops")

    def gflops(ms):
        g = flop / ms / 1e6
        return f"{g:.1f}" + (f" ({100 * g / peak:.0f} %)" if peak else "")

    rows = [
        ("", "ms (min)", "GFLOP/s (of peak)", "matches", "memory"),
        (f"eepnet-core, {ours['kernel']} kernel", f"{ours['ms_min']:.2f}", gflops(ours["ms_min"]),
         str(ours["matches"]), f"{ours['scratch_bytes'] / 1e6:.2f} MB scratch"),
        (f"eepnet-core, {portable['kernel']} kernel", f"{portable['ms_min']:.2f}",
         gflops(portable["ms_min"]), str(portable["matches"]),
         f"{portable['scratch_bytes'] / 1e6:.2f} MB scratch"),
        ("numpy dual softmax", f"{peer_ms:.2f}", f"{flop / 2 / peer_ms / 1e6:.1f}*",
         str(len(want)), f"{3 * 4 * n_r * n_c / 1e6:.0f}+ MB (N_r x N_c f32 temporaries)"),
    ]
    widths = [max(len(r[k]) for r in rows) for k in range(5)]
    source = f"inputs {args.input}" if args.input else f"seed {args.seed}"
    print(f"matching {n_r} x {n_c} x {c}, threshold {args.threshold}, {source}, "
          f"numpy BLAS threads {args.threads}, ours tile {ours['tile']} "
          f"features {'+'.join(ours['target_features'])}, "
          + (f"FMA peak of this core {peak:.1f} GFLOP/s" if peak else "FMA peak not measured"))
    for r in rows:
        print("  ".join(v.rjust(widths[k]) if k else v.ljust(widths[k]) for k, v in enumerate(r)))
    print("GFLOP/s counts two full passes over S (4 N_r N_c C flop); pass 2 scores only the rows "
          "some column chose, so the layer does less. * numpy computes S once.")
    print(f"matches agree with numpy: {ours['kernel']} {same} (ours {len(got)}, numpy {len(want)}, "
          f"only ours {len(set(got) - set(want))}, only numpy {len(set(want) - set(got))}, "
          f"worst score difference {worst:.2e}); portable {same_p} ({worst_p:.2e}); "
          f"{ours['kernel']} and portable identical: {kernels_same}")
    print(f"ratio numpy / ours: {peer_ms / ours['ms_min']:.2f}")
    print(json.dumps({
        "ours_ms": ours["ms_min"], "peer_ms": peer_ms, "peer": "numpy float32 dual softmax",
        "kernel": ours["kernel"], "portable_ms": portable["ms_min"],
        "fma_peak_gflops": peak, "gflops": flop / ours["ms_min"] / 1e6,
        "n_r": n_r, "n_c": n_c, "dim": c, "ratio": peer_ms / ours["ms_min"],
        "agree": agree, "kernels_identical": kernels_same, "matches": len(got),
        "numpy_threads": args.threads, "target_features": ours["target_features"],
        "input": str(args.input) if args.input else None,
    }))
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
