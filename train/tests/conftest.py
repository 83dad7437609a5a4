"""Shared fixtures: the `eepnet` binary and a tiny dataset built by it from two real frames."""
from __future__ import annotations

import os
import pathlib
import subprocess

import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "train"))
KITTI = ROOT.parent / "shared" / "data" / "kitti"


def eepnet_bin() -> str:
    b = os.environ.get("EEPNET_BIN")
    if not b:
        target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
        b = str(pathlib.Path(target) / "debug" / "eepnet")
    if not pathlib.Path(b).exists():
        pytest.fail(f"eepnet binary not found at {b}: build it (cargo build -p eepnet-host) or set EEPNET_BIN")
    return b


@pytest.fixture(scope="session")
def eepnet() -> str:
    return eepnet_bin()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, eepnet) -> pathlib.Path:
    out = tmp_path_factory.mktemp("ds") / "kitti2"
    subprocess.run(
        [eepnet, "dataset", "--data", str(KITTI), "--out", str(out), "--perturbations", "2",
         "--seed", "5", "--max-frames", "2", "--shard-size", "3"],
        check=True, capture_output=True, text=True,
    )
    return out
