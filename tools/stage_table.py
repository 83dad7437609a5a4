#!/usr/bin/env python3
"""Markdown rows of the stage table (tools/stage_table.sh) from its eval JSONs: for each set, the
paper's pipeline, the prior alone (the JSON's `prior`) and the final pose. Standard library only.

    tools/stage_table.py OUT
"""
import json
import sys
from pathlib import Path

SETS = [
    ("kitti_raw", "`kitti_raw` (validation), K = 10, seed 0"),
    ("s31", "synthetic held-out seed 31 (10 frames), K = 3"),
    ("r42", "synthetic rig42 (pitch 4, roll -2 deg, lever arm; 15 frames), K = 2"),
]


def pct(v):
    return f"{100 * v:.2f} %"


def row(label, stage, s, psi=None, improved=None):
    ci = s["acc_ci95"]
    cells = [
        label,
        stage,
        f"{pct(s['acc'])} ({100 * ci[0]:.1f} .. {100 * ci[1]:.1f})",
        f"{s['rre']['median']:.2f} / {s['rre']['p90']:.1f} deg",
        f"{s['rte']['median']:.3f} / {s['rte']['p90']:.2f} m",
        "-" if improved is None else f"{100 * improved:.0f} %",
        "-" if psi is None else
        f"{psi['median_deg']:.2f} / {psi['p90_deg']:.1f} deg, {100 * psi['within_1deg']:.0f} % within 1 deg",
        f"{100 * s['failed_rate']:.1f} %",
    ]
    return "| " + " | ".join(cells) + " |"


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/eepnet-stage-table")
    print("| set | stage | Acc (95 % CI) | RRE median / p90 | RTE median / p90 "
          "| improved on the prior | azimuth error median / p90 | no pose |")
    print("|---|---|---|---|---|---|---|---|")
    for name, label in SETS:
        try:
            geo = json.loads((out / f"{name}-geometry.json").read_text())
            paper = json.loads((out / f"{name}-paper.json").read_text())
        except FileNotFoundError as e:
            sys.exit(f"{e.filename}: missing (run tools/stage_table.sh {out})")
        label = f"{label}, {geo['cases']} cases"
        print(row(label, "paper pipeline", paper))
        if geo.get("prior"):
            print(row(label, "prior (of the hypothesis that went on)", geo["prior"], geo.get("psi")))
        print(row(label, "final (+ guided matching)", geo, geo.get("psi"),
                  geo.get("improved_on_prior")))


if __name__ == "__main__":
    main()
