#!/usr/bin/env bash
# The model card's accuracy table for one ONNX file: every test set under the paper's protocol
# with `eepnet eval`, with and without the azimuth window, and the demo over 20 scene seeds.
#
#   train/evaluate_model.sh MODEL.onnx OUT_DIR [SETS]
#
# SETS (default "raw s31 kitti demo"): raw = ../shared/data/kitti_raw (never trained on), K = 10,
# seed 0; s31 = 30 held-out synthetic streets of seed 31, K = 5, seed 31; kitti =
# ../shared/data/kitti (trained on, other perturbation seeds), K = 5, seed 0; demo = `eepnet
# demo --scene-seed S` for S = 1..20 with the default perturbation. Each eval writes
# OUT_DIR/<set>-<window>.json; the summary lines go to OUT_DIR/summary.txt.
# EEPNET_BIN picks the binary (default: the dev build), WINDOWS the window modes
# (default "model off").
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
model="$(realpath "$1")"
out="$2"
sets="${3:-raw s31 kitti demo}"
bin="${EEPNET_BIN:-${CARGO_TARGET_DIR:-$HOME/.cache/eepnet-rs/target}/debug/eepnet}"
windows="${WINDOWS:-model off}"
mkdir -p "$out"
cd "$root"
summary="$out/summary.txt"
run_eval() { # NAME DATA K SEED
    for w in $windows; do
        local json="$out/$1-$w.json"
        "$bin" eval --data "$2" --perturbations "$3" --seed "$4" --features model --model "$model" \
            --window "$w" --json "$json" > "$out/$1-$w.txt" 2>&1
        python3 - "$json" "$1" "$w" >> "$summary" <<'EOF'
import json, sys
j = json.load(open(sys.argv[1]))
cases = j["per_case"]
ok = [c for c in cases if c["ok"]]
def med(v):
    v = sorted(v)
    return v[len(v) // 2] if v else float("nan")
win = (j.get("window") or {}).get("summary") or {}
print(f"{sys.argv[2]:<6} window={sys.argv[3]:<6} cases {j['cases']:>4} Acc {100*j['acc']:6.2f} % "
      f"[{100*j['acc_ci95'][0]:.1f}, {100*j['acc_ci95'][1]:.1f}] "
      f"RTE {j['rte_mean']:.2f} +- {j['rte_std']:.2f} m (median {med([c['rte_m'] for c in cases]):.2f}) "
      f"RRE {j['rre_mean']:.2f} +- {j['rre_std']:.2f} deg (median {med([c['rre_deg'] for c in cases]):.2f}) "
      f"no pose {100*j['failed_rate']:.0f} % true share {100*j['true_share']:.1f} % "
      f"window used {100*win.get('used', 0):.0f} % within32 {100*win.get('within_32', 0):.0f} % "
      f"total ms median {j['latency_ms']['total']['median']:.0f}")
EOF
    done
}
for s in $sets; do
    case "$s" in
        raw) run_eval raw ../shared/data/kitti_raw 10 0 ;;
        kitti) run_eval kitti ../shared/data/kitti 5 0 ;;
        s31)
            [[ -f /tmp/eepnet-s31/.complete ]] || {
                rm -rf /tmp/eepnet-s31
                "$bin" synth --out /tmp/eepnet-s31 --frames 30 --seed 31 > /dev/null
                touch /tmp/eepnet-s31/.complete
            }
            run_eval s31 /tmp/eepnet-s31 5 31 ;;
        demo)
            for w in $windows; do
                n=0
                for seed in $(seq 1 20); do
                    if "$bin" demo --scene-seed "$seed" --model "$model" --window "$w" --out "$out" --json \
                        > "$out/demo-$w-$seed.txt" 2>&1 \
                        && grep -q '"accurate":true' "$out/demo-$w-$seed.txt"; then
                        n=$((n + 1))
                    fi
                done
                echo "demo   window=$w accurate in $n of 20 scene seeds (perturbation seed 1)" >> "$summary"
            done ;;
        *) echo "unknown set $s" >&2; exit 1 ;;
    esac
done
cat "$summary"
