#!/usr/bin/env bash
# How `eepnet calibrate`'s pooled extrinsic improves with the number of frames (issue 18's
# measurement): on the validation drive as a ROS 2 recording (tests/mcap/make_bag.py, the
# reference writer; kitti_raw drive 0005, 14 frames, never trained on) and on a synthetic drive
# (`eepnet synth --seed 41`, 50 frames, one extrinsic), with 1, 5, 14 / 1, 5, 20, 50 evenly
# spaced frames, with the shipped model and with the window model when MODEL has a view head.
#
#   tools/calibrate_vs_frames.sh [OUT]      # EEPNET_BIN, MODEL, WINDOW (off|model) to change
#
# Prints one line per run (frames, verdict, geodesic error, translation error) and writes
# OUT/table.md. Each run's outputs stay in OUT/<set>-<frames>/.
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-/tmp/eepnet-calibrate-vs-frames}"
bin="${EEPNET_BIN:-${CARGO_TARGET_DIR:-$HOME/.cache/eepnet-rs/target}/debug/eepnet}"
model="${MODEL:-$root/models/eepnet-micro.onnx}"
window="${WINDOW:-off}"
drive="$root/../shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0005_sync"
[[ -x "$bin" ]] || { echo "no eepnet at $bin (cargo build -p eepnet-host, or set EEPNET_BIN)" >&2; exit 1; }
mkdir -p "$out"
if [[ ! -f "$out/bags/drive_zstd.mcap" ]]; then
    "$("$root/tools/venv" tests)" "$root/tests/mcap/make_bag.py" --drive "$drive" --out "$out/bags" >&2
fi
if [[ ! -f "$out/synth41/.complete" ]]; then
    rm -rf "$out/synth41"
    "$bin" synth --out "$out/synth41" --frames 50 --seed 41 >&2 && touch "$out/synth41/.complete"
fi
table="$out/table.md"
echo "| set | frames | verdict | pooled inliers | geodesic error (deg) | translation error (m) |" > "$table"
echo "|---|---|---|---|---|---|" >> "$table"
run() { # NAME N SOURCE-ARGS...
    local name="$1" n="$2"; shift 2
    local dir="$out/$name-$n"
    "$bin" calibrate "$@" --max-frames "$n" --out "$dir" --features model --model "$model" \
        --window "$window" > "$dir.log" 2>&1
    python3 - "$dir/calibration.json" "$name" "$n" >> "$table" <<'PY'
import json, sys
p, name, n = sys.argv[1:]
try:
    j = json.load(open(p))
except OSError:
    print(f"| {name} | {n} | no output | | | |"); sys.exit()
q = j.get("quality", {}); e = (j.get("reference") or {}).get("error") or {}
g = e.get("geodesic_deg"); t = e.get("translation_m")
fmt = lambda v, d: "" if v is None else f"{v:.{d}f}"
print(f"| {name} | {n} | {q.get('verdict', '?')} | {q.get('inliers', '')} | {fmt(g, 2)} | {fmt(t, 3)} |")
PY
    tail -1 "$table"
}
for n in 1 5 14; do run validation-bag "$n" --bag "$out/bags/drive_zstd.mcap"; done
for n in 1 5 20 50; do run synthetic-41 "$n" --data "$out/synth41"; done
echo "table: $table"
