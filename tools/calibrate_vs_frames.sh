#!/usr/bin/env bash
# How `eepnet calibrate` (pooled dense refinement, docs/calibrate.md) improves with the number of
# frames (issue 25's measurement), with no initial guess:
#   - the validation drive as a ROS 2 recording (tests/mcap/make_bag.py, the reference writer;
#     kitti_raw drive 0005, 14 frames, never trained on; as recorded), 1, 5, 14 frames;
#   - a synthetic drive on KITTI's level rig (`eepnet synth --seed 41`, 50 frames), 1, 5, 20, 50;
#   - synthetic drives whose rig breaks the level assumption, 1, 5, 20, 50:
#       rig42:  pitch 4 deg, roll -2 deg, lever arm (0.3, -0.4, 0.2) m;
#       side43: a side camera (azimuth 90 deg), pitch 3 deg, lever arm (0.2, 0.6, -0.1) m;
#   - rig42 again with --prior: its true extrinsic turned 1 deg and moved 0.1 m (the prior a CAD
#     drawing or a last calibration gives), 20 frames.
#
#   tools/calibrate_vs_frames.sh [OUT]      # EEPNET_BIN, MODEL, REFINE (edges|mi|off) to change
#
# One core (taskset -c 0 when there is taskset). Prints one line per run and writes OUT/table.md
# (set, frames, verdict, geodesic error, translation error, the per-axis sigma, wall time). Each
# run's outputs stay in OUT/<set>-<frames>/, its log in OUT/<set>-<frames>.log.
set -uo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-/tmp/eepnet-calibrate-vs-frames}"
bin="${EEPNET_BIN:-${CARGO_TARGET_DIR:-$HOME/.cache/eepnet-rs/target}/debug/eepnet}"
# No --model unless MODEL names one: calibrate's own built-in default (models/eepnet-micro-cpu.onnx).
# $EEPNET_MODEL would replace that default too: unset for the runs.
unset EEPNET_MODEL
model_args=()
[[ -n "${MODEL:-}" ]] && model_args=(--model "$MODEL")
refine="${REFINE:-edges}"
drive="$root/../shared/data/kitti_raw/2011_09_26/2011_09_26_drive_0005_sync"
[[ -x "$bin" ]] || { echo "no eepnet at $bin (cargo build -p eepnet-host, or set EEPNET_BIN)" >&2; exit 1; }
one_core=()
command -v taskset >/dev/null && one_core=(taskset -c 0)
mkdir -p "$out"
if [[ ! -f "$out/bags/drive_zstd.mcap" ]]; then
    "$("$root/tools/venv" tests)" "$root/tests/mcap/make_bag.py" --drive "$drive" --out "$out/bags" >&2
fi
synth() { # NAME SEED ARGS...
    local name="$1" seed="$2"; shift 2
    if [[ ! -f "$out/$name/.complete" ]]; then
        rm -rf "$out/$name"
        "$bin" synth --out "$out/$name" --frames 50 --seed "$seed" "$@" >&2 && touch "$out/$name/.complete"
    fi
}
synth synth41 41
synth rig42 42 --rig-pitch-deg 4 --rig-roll-deg -2 --rig-lever-m 0.3,-0.4,0.2
synth side43 43 --rig-azimuth-deg 90 --rig-pitch-deg 3 --rig-lever-m 0.2,0.6,-0.1
# The prior for rig42: its true extrinsic (every frame alike) turned 1 deg about (1, 1, 0) / sqrt 2
# and moved (0.08, -0.05, 0.05) m, as a 3 x 4 matrix.
python3 - "$out/rig42/calib/000000.txt" "$out/prior_rig42.txt" <<'PY'
import math, sys
rows = {l.split(':')[0]: [float(v) for v in l.split(':')[1].split()] for l in open(sys.argv[1]) if ':' in l}
def mat(v, r, c): return [v[i * c:(i + 1) * c] for i in range(r)]
def mul(a, b): return [[sum(a[i][k] * b[k][j] for k in range(len(b))) for j in range(len(b[0]))] for i in range(len(a))]
p2, r0, tr = rows['P2'], rows['R0_rect'], rows['Tr_velo_to_cam']
fx, fy, cx, cy, tz = p2[0], p2[5], p2[2], p2[6], p2[11]
base = [(p2[3] - cx * tz) / fx, (p2[7] - cy * tz) / fy, tz]
R0 = mat(r0, 3, 3); T = mat(tr, 3, 4)
RT = mul(R0, T)                                   # rect * Tr (3 x 4)
for i in range(3): RT[i][3] += base[i]            # + baseline
a = math.radians(1.0); ax = [1 / math.sqrt(2), 1 / math.sqrt(2), 0.0]
K = [[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]]
KK = mul(K, K)
Rp = [[(1 if i == j else 0) + math.sin(a) * K[i][j] + (1 - math.cos(a)) * KK[i][j] for j in range(3)] for i in range(3)]
R = mul(Rp, [r[:3] for r in RT]); t = [sum(Rp[i][k] * RT[k][3] for k in range(3)) for i in range(3)]
t = [t[0] + 0.08, t[1] - 0.05, t[2] + 0.05]
open(sys.argv[2], 'w').write(' '.join(f'{v:.12f}' for i in range(3) for v in R[i] + [t[i]]) + '\n')
PY
table="$out/table.md"
echo "| set | frames | verdict | geodesic error (deg) | translation error (m) | one sigma rx ry rz (deg) | one sigma tx ty tz (m) | unconstrained | time (s) |" > "$table"
echo "|---|---|---|---|---|---|---|---|---|" >> "$table"
run() { # NAME N SOURCE-ARGS...
    local name="$1" n="$2"; shift 2
    local dir="$out/$name-$n"
    local t0; t0=$(date +%s.%N)
    "${one_core[@]}" "$bin" calibrate "$@" --max-frames "$n" --out "$dir" --features model "${model_args[@]}" \
        --refine "$refine" --cnn-threads 1 > "$dir.log" 2>&1
    local dt; dt=$(python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$t0" "$(date +%s.%N)")
    python3 - "$dir/calibration.json" "$name" "$n" "$dt" >> "$table" <<'PY'
import json, sys
p, name, n, dt = sys.argv[1:]
try:
    j = json.load(open(p))
except OSError:
    print(f"| {name} | {n} | no output | | | | | | {dt} |"); sys.exit()
q = j.get("quality", {}); e = (j.get("reference") or {}).get("error") or {}
g = e.get("geodesic_deg"); t = e.get("translation_m")
fmt = lambda v, d: "" if v is None else f"{v:.{d}f}"
u = j.get("uncertainty") or {}
sr = " ".join(fmt((u.get(a) or {}).get("sigma"), 3) for a in ("rx", "ry", "rz"))
st = " ".join(fmt((u.get(a) or {}).get("sigma"), 3) for a in ("tx", "ty", "tz"))
un = ", ".join(q.get("unconstrained_axes") or []) or "-"
print(f"| {name} | {n} | {j.get('verdict', '?')} | {fmt(g, 3)} | {fmt(t, 3)} | {sr} | {st} | {un} | {dt} |")
PY
    tail -1 "$table"
}
for n in 1 5 14; do run validation-bag "$n" --bag "$out/bags/drive_zstd.mcap"; done
for n in 1 5 20 50; do run synth41 "$n" --data "$out/synth41"; done
for n in 1 5 20 50; do run rig42 "$n" --data "$out/rig42"; done
for n in 1 5 20 50; do run side43 "$n" --data "$out/side43"; done
run rig42-prior 20 --data "$out/rig42" --prior "$out/prior_rig42.txt"
echo "table: $table"
