"""The PyTorch matching layer and the core's (through `eepnet match-bench`) agree: same matches,
scores within 1e-5."""
import json
import struct
import subprocess

import numpy as np
import torch

from eepnet_train.model import MatchingLayer


def run_core(eepnet, tmp_path, w, d_r, d_c):
    f = tmp_path / "match.bin"
    with open(f, "wb") as fh:
        fh.write(struct.pack("<III", len(d_r), len(d_c), d_r.shape[1]))
        fh.write(w.astype("<f4").tobytes())
        fh.write(d_r.astype("<f4").tobytes())
        fh.write(d_c.astype("<f4").tobytes())
    p = subprocess.run([eepnet, "match-bench", "--input", str(f), "--emit-matches", "--repeats", "1"],
                       check=True, capture_output=True, text=True)
    return json.loads(p.stdout.strip().splitlines()[-1])["pairs"]


def test_same_matches_and_scores(eepnet, tmp_path):
    torch.manual_seed(3)
    dim, nr, nc = 64, 700, 500
    layer = MatchingLayer(dim)
    with torch.no_grad():
        # near-identity projections (as a trained layer), small matchability weights
        for lin in (layer.proj_r, layer.proj_c):
            lin.weight.copy_(3.0 * torch.eye(dim) + 0.1 * torch.randn(dim, dim))
        for z in (layer.z_r, layer.z_c):
            z.weight.mul_(0.5)
    d_r = torch.nn.functional.normalize(torch.randn(nr, dim), dim=1)
    d_c = torch.nn.functional.normalize(torch.randn(nc, dim), dim=1)
    d_c[:300] = torch.nn.functional.normalize(d_r[:300] + 0.3 * torch.randn(300, dim), dim=1)
    ours = layer.matches(d_r, d_c, threshold=0.0)
    core = run_core(eepnet, tmp_path, layer.flat_weights().numpy(), d_r.numpy(), d_c.numpy())
    assert len(ours) > 100
    assert [(i, j) for i, j, _ in ours] == [(int(r), int(c)) for r, c, _ in core]
    err = max(abs(a[2] - float(b[2])) for a, b in zip(ours, core))
    assert err < 1e-5, err


def test_flat_weights_round_trip():
    a, b = MatchingLayer(8), MatchingLayer(8)
    b.load_flat(a.flat_weights())
    assert torch.equal(a.flat_weights(), b.flat_weights())
    assert a.flat_weights().numel() == 2 * (8 * 8 + 8 + 8 + 1)
