"""The fall cone study of docs/contact.md: s_u,calc / s_u,model against h (seed Fig. 23)
and the cone's time histories (seed Fig. 25-28) for the 30 deg - 100 g cone.

    .venv/bin/python tools/fall_cone_study.py --ranks 2            # runs h = 4, 2, 1 mm
    .venv/bin/python tools/fall_cone_study.py --redraw --dir DIR   # only redraws

Writes out/fall_cone/h<h>.{json,csv}, docs/study/fall_cone.csv,
docs/img/fall_cone_convergence.png and docs/img/fall_cone_history.png.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HS = (0.004, 0.002, 0.001)
HAZELL_DEPTH, HAZELL_TIME = 0.0195, 0.1  # seed §3.2.1: 19.5 mm in about 0.1 s


def run(h, ranks, out):
    stem = os.path.join(out, f"h{h:g}")
    cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file",
           os.path.join(ROOT, "options", "fall_cone_30.opts"), "-mpm_h", repr(h),
           "-cone_history", stem + ".csv", "-mpm_summary", stem + ".json",
           "-mpm_monitor_seconds", "0"]
    subprocess.run(cmd, check=True, cwd=ROOT)


def load(out):
    rows = []
    for h in HS:
        stem = os.path.join(out, f"h{h:g}")
        if not os.path.exists(stem + ".json"):
            continue
        with open(stem + ".json") as fh:
            s = json.load(fh)
        hist = np.genfromtxt(stem + ".csv", delimiter=",", names=True)
        rows.append((h, s, hist))
    return rows


def draw(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(os.path.join(ROOT, "docs", "study"), exist_ok=True)
    with open(os.path.join(ROOT, "docs", "study", "fall_cone.csv"), "w") as fh:
        fh.write("h,depth_max,su_calculated,su_model,ratio,time_of_depth_max,wall_time_s,"
                 "ranks\n")
        for h, s, _ in rows:
            c = s["cone"]
            fh.write(f"{h},{c['depth_max']},{c['su_calculated']},{c['su_model']},"
                     f"{c['ratio']},{c['time_of_depth_max']},{s['wall_time_s']},{s['ranks']}\n")
    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    hs = [1e3 * h for h, _, _ in rows]
    ax.plot(hs, [s["cone"]["ratio"] for _, s, _ in rows], "o-")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("cell size h [mm]")
    ax.set_ylabel(r"$s_{u,calc} / s_{u,model}$")
    ax.set_title("30° - 100 g fall cone: convergence")
    fig.tight_layout()
    fig.savefig(os.path.join(ROOT, "docs", "img", "fall_cone_convergence.png"), dpi=120)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    for h, _, d in rows:
        z0 = d["y"][0]
        lab = f"h = {1e3 * h:g} mm"
        axes[0, 0].plot(d["time"], 1e3 * (z0 - d["y"]), label=lab)
        axes[0, 1].plot(d["time"], -d["vy"], label=lab)
        axes[1, 0].plot(d["time"], d["ay"], label=lab, lw=0.8)
        axes[1, 1].plot(d["time"], d["fy"], label=lab, lw=0.8)
    axes[0, 0].plot([HAZELL_TIME], [1e3 * HAZELL_DEPTH], "k*", ms=10, label="Hazell (19.5 mm)")
    for a, t in zip(axes.flat, ("depth [mm]", "downward velocity [m/s]",
                                "acceleration [m/s²]", "contact force [N]"), strict=True):
        a.set_ylabel(t)
        a.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for a in axes[1]:
        a.set_xlabel("time [s]")
    fig.suptitle("30° - 100 g fall cone into kaolin, s_u = 2.76 kPa (w = 51 %)")
    fig.tight_layout()
    fig.savefig(os.path.join(ROOT, "docs", "img", "fall_cone_history.png"), dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--dir", default=os.path.join(ROOT, "out", "fall_cone"))
    ap.add_argument("--redraw", action="store_true", help="only redraw from --dir")
    a = ap.parse_args(argv)
    os.makedirs(a.dir, exist_ok=True)
    if not a.redraw:
        for h in HS:
            run(h, a.ranks, a.dir)
    draw(load(a.dir))


if __name__ == "__main__":
    main()
