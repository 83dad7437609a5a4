#!/usr/bin/env bash
# Builds every training and validation set the shipped model uses, with `eepnet` (the core's
# front end is the only preprocessing), into OUT (default /tmp/eepnet-data):
#
#   train/build_data.sh [OUT]          # EEPNET_BIN=path/to/eepnet to pick the binary
#
# Real training frames: ../shared/data/kitti (28 frames, 16 perturbations) and the raw drive
# 2011_09_26_drive_0013 in ../shared/data/train/kitti_raw (48 frames, 12 perturbations).
# Real validation: the three object frames of ../shared/data/train/kitti (two recording days
# the other sets do not share scenes with; 16 perturbations). Synthetic: 300 streets of seed 1
# (2 perturbations) for training, 24 of seed 9 for validation. ../shared/data/kitti_raw (drive
# 0005) is never used here: it is the real test drive.
# Each step is skipped when its output is complete (its manifest exists), so a rerun resumes.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-/tmp/eepnet-data}"
bin="${EEPNET_BIN:-${CARGO_TARGET_DIR:-$HOME/.cache/eepnet-rs/target}/debug/eepnet}"
shared="$root/../shared/data"
[[ -x "$bin" ]] || { echo "no eepnet binary at $bin (cargo build -p eepnet-host, or set EEPNET_BIN)" >&2; exit 1; }
mkdir -p "$out"
dataset() { # NAME DATA K SEED
    if [[ -f "$out/$1/manifest.json" ]]; then echo "$1: present"; return; fi
    rm -rf "$out/$1"
    "$bin" dataset --data "$2" --out "$out/$1" --perturbations "$3" --seed "$4"
}
synth() { # NAME FRAMES SEED
    if [[ -d "$out/$1/velodyne" && $(ls "$out/$1/velodyne" | wc -l) -ge $2 && -f "$out/$1/.complete" ]]; then
        echo "$1: present"; return
    fi
    rm -rf "$out/$1"
    "$bin" synth --out "$out/$1" --frames "$2" --seed "$3" --jitter-deg 1.5 --jitter-m 0.05
    touch "$out/$1/.complete"
}
dataset ds-kitti "$shared/kitti" 16 100
dataset ds-raw13 "$shared/train/kitti_raw" 12 110
dataset ds-val-kitti "$shared/train/kitti" 16 120
synth s1 300 1
dataset ds-s1 "$out/s1" 2 200
synth s9 24 9
dataset ds-val-s9 "$out/s9" 1 900
echo "datasets ready in $out"
