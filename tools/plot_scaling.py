#!/usr/bin/env python3
"""Draws the scaling benchmark's rows (host/benches/scaling.rs --out FILE.json) as one PNG:
per-stage time against N for each map size (left), workspace bytes against N (right).

    PY=$(tools/venv train); $PY tools/plot_scaling.py scaling.json docs/scaling.png
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STAGES = ["front end", "CNN", "matching", "correspondences", "pose"]


def main(src, dst):
    rows = json.load(open(src))
    maps = sorted({tuple(r["map"]) for r in rows})
    fig, (ax, ax_mem) = plt.subplots(1, 2, figsize=(12, 4.5))
    styles = ["-", "--", ":"]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for m, style in zip(maps, styles):
        rs = sorted((r for r in rows if tuple(r["map"]) == m), key=lambda r: r["asked"])
        n = [min(r["edges"]) for r in rs]
        for stage, colour in zip(STAGES + ["total"], colours):
            if stage == "total":
                y = [sum(r["ms"].values()) for r in rs]
            else:
                y = [r["ms"][stage] for r in rs]
            label = f"{stage}" if m == maps[1] else None
            ax.plot(n, y, style, color=colour, marker="o", ms=3, label=label)
        ax_mem.plot(n, [r["workspace_bytes"] / 1e6 for r in rs], style, marker="o", ms=3,
                    color="k", label=f"map {m[0]} x {m[1]}")
    ax.set_xlabel("edge pixels found per side, min(N_r, N_c)")
    ax.set_ylabel("ms, one core (median)")
    ax.set_yscale("log")
    ax.set_title("per-stage time (solid 32x512 ... dashed 64x1024 ... dotted 128x2048)",
                 fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax_mem.set_xlabel("edge pixels found per side, min(N_r, N_c)")
    ax_mem.set_ylabel("core workspace, MB")
    ax_mem.set_title("per-frame memory of the core", fontsize=9)
    ax_mem.grid(True, alpha=0.3)
    ax_mem.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(dst, dpi=110)
    print(f"wrote {dst}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
