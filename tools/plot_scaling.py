#!/usr/bin/env python3
"""Draws the scaling benchmark's rows (host/benches/scaling.rs --out FILE.json) as one PNG:
per-stage time against N for each map width (left), time against the corridor radius at
64 x 1024 and N = 3000 (middle; radius 0 is dense matching), workspace bytes against N (right).

    PY=$(tools/venv train); $PY tools/plot_scaling.py scaling.json docs/scaling.png
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STAGES = ["front end", "CNN", "azimuth", "matching", "pose"]
DEFAULT_CORRIDOR = 12.0


def main(src, dst):
    rows = json.load(open(src))
    by_n = [r for r in rows if not r.get("corridor_sweep", False)]
    maps = sorted({tuple(r["map"]) for r in by_n}, key=lambda m: m[0] * m[1])
    fig, (ax, ax_c, ax_mem) = plt.subplots(1, 3, figsize=(16, 4.5))
    styles = ["-", "--", ":"]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for m, style in zip(maps, styles):
        rs = sorted((r for r in by_n if tuple(r["map"]) == m), key=lambda r: r["asked"])
        n = [min(r["edges"]) for r in rs]
        for stage, colour in zip(STAGES + ["total"], colours):
            if stage == "total":
                y = [sum(r["ms"].values()) for r in rs]
            else:
                y = [r["ms"][stage] for r in rs]
            label = f"{stage}" if m == maps[0] else None
            ax.plot(n, y, style, color=colour, marker="o", ms=3, label=label)
        ax_mem.plot(n, [r["workspace_bytes"] / 1e6 for r in rs], style, marker="o", ms=3,
                    color="k", label=f"map {m[0]} x {m[1]}")
    sweep = sorted((r for r in rows if r.get("corridor_sweep", False)),
                   key=lambda r: r["corridor_px"])
    radius = [r.get("corridor_px", DEFAULT_CORRIDOR) for r in sweep]
    for stage, colour in zip(["matching", "pose", "total"], colours[3:]):
        y = [sum(r["ms"].values()) if stage == "total" else r["ms"][stage] for r in sweep]
        ax_c.plot(radius, y, "-", color=colour, marker="o", ms=3, label=stage)
    ax.set_xlabel("edge pixels found per side, min(N_r, N_c)")
    ax.set_ylabel("ms, one core (median)")
    ax.set_yscale("log")
    ax.set_title("per-stage time (solid 64x1024, dashed 64x2048, dotted 64x4096)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax_c.set_xlabel("corridor radius, crop px (0: dense matching)")
    ax_c.set_ylabel("ms, one core (median)")
    ax_c.set_title(f"64 x {maps[0][1]}, N = 3000: guided matching alone (0: dense alone)",
                   fontsize=9)
    ax_c.grid(True, alpha=0.3)
    ax_c.legend(fontsize=8)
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
