#!/usr/bin/env bash
# The geometry-first pipeline stage by stage (issue 24's table; models/README.md): for each set,
# the paper's pipeline, the prior alone and the final pose, with the shipped model.
#   - `kitti_raw` (the validation drive, never trained on), K = 10, seed 0;
#   - a held-out synthetic drive (`eepnet synth --frames 10 --seed 31`), K = 3, seed 0;
#   - a rig that breaks the level assumption (`--seed 42`, pitch 4 deg, roll -2 deg, lever arm
#     (0.3, -0.4, 0.2) m; 50 frames, the first 15 evaluated), K = 2, seed 0.
#
#   tools/stage_table.sh [OUT]      # EEPNET_BIN to choose the binary
#
# One core (taskset -c 0 when there is taskset). Writes OUT/<set>-<pipeline>.json and prints the
# markdown rows (tools/stage_table.py).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-/tmp/eepnet-stage-table}"
bin="${EEPNET_BIN:-${CARGO_TARGET_DIR:-$HOME/.cache/eepnet-rs/target}/debug/eepnet}"
[[ -x "$bin" ]] || { echo "no eepnet at $bin (cargo build -p eepnet-host, or set EEPNET_BIN)" >&2; exit 1; }
one_core=()
command -v taskset >/dev/null && one_core=(taskset -c 0)
mkdir -p "$out"
# The synthetic sets are made once per OUT (delete them after changing `synth`).
[[ -f "$out/s31/synth.json" ]] || "$bin" synth --out "$out/s31" --frames 10 --seed 31 >&2
[[ -f "$out/r42/synth.json" ]] || "$bin" synth --out "$out/r42" --frames 50 --seed 42 \
    --rig-pitch-deg 4 --rig-roll-deg=-2 --rig-lever-m 0.3,-0.4,0.2 >&2
run() { # name data k extra...
    local name=$1 data=$2 k=$3; shift 3
    for p in geometry paper; do
        echo "$name, pipeline $p" >&2
        local log="$out/$name-$p.log"
        ${one_core[@]+"${one_core[@]}"} "$bin" eval --data "$data" --perturbations "$k" --seed 0 \
            --threads 1 --pipeline "$p" "$@" --json "$out/$name-$p.json" > "$log" 2>&1 \
            || { echo "eval failed ($log):" >&2; tail -n 20 "$log" >&2; exit 1; }
    done
}
run kitti_raw "$root/../shared/data/kitti_raw" 10
run s31 "$out/s31" 3
run r42 "$out/r42" 2 --frames 15
python3 "$root/tools/stage_table.py" "$out"
