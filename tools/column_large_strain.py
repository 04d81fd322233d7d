"""Issue 18 study: the confined self-weight column at 6.8 % and 25 % compression, every
shape, four grids, both implicit frames (updated, total Lagrangian), 4 load steps; raw and
recovered (double-mapped) stress errors and the displacement error.  Writes
docs/study/column_strain.csv and docs/img/column_strain.png.

    .venv/bin/python tools/column_large_strain.py [--ranks 2] [--load-steps 4]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = {"6.8 %": "options/column_self_weight.opts", "25 %": "options/column_large_strain.opts"}
SHAPES = ("ugimp", "cpgimp", "cpdi1", "cpdi2", "bspline2")
HS = (0.125, 0.0625, 0.03125, 0.015625)


def run(opts, shape, h, ranks, extra):
    with tempfile.TemporaryDirectory() as d:
        js = os.path.join(d, "s.json")
        cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file",
               opts, "-mpm_shape", shape, "-mpm_h", repr(h), "-mpm_summary", js, *extra]
        p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if p.returncode:
            return None
        with open(js) as fh:
            return json.load(fh)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--load-steps", default="4")
    ap.add_argument("--replot", action="store_true", help="redraw from the CSV only")
    a = ap.parse_args()
    if a.replot:
        with open(os.path.join(ROOT, "docs", "study", "column_strain.csv")) as fh:
            rows = [{k: (float(v) if k in ("h", "stress", "stress_recovered", "displacement")
                         else int(v) if k == "load_steps" else v) for k, v in r.items()}
                    for r in csv.DictReader(fh)]
        return plot(rows)
    rows = []
    for label, opts in CASES.items():
        for frame in ("updated", "total"):
            steps = a.load_steps
            for shape in SHAPES:
                for h in HS:
                    s = run(opts, shape, h, a.ranks, ["-mpm_load_steps", steps,
                                                      "-mpm_implicit_frame", frame])
                    e = s["errors"] if s else {}
                    row = {"compression": label, "frame": frame, "load_steps": int(steps),
                           "shape": shape,
                           "h": h, "stress": e.get("stress_normalised", np.nan),
                           "stress_recovered": e.get("stress_recovered_normalised", np.nan),
                           "displacement": e.get("displacement_rms", np.nan),
                           "max_compression": e.get("max_vertical_compression", np.nan),
                           "wall_s": s["wall_time_s"] if s else np.nan}
                    rows.append(row)
                    print(row, flush=True)
    os.makedirs(os.path.join(ROOT, "docs", "study"), exist_ok=True)
    with open(os.path.join(ROOT, "docs", "study", "column_strain.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows)


def plot(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = rows[0]["load_steps"]
    fig, ax = plt.subplots(2, 3, figsize=(13, 7), layout="constrained")
    for i, label in enumerate(CASES):
        for j, (key, name) in enumerate((("stress", "particle stress error"),
                                         ("stress_recovered", "recovered stress error"),
                                         ("displacement", "displacement error (rms / |u_top|)"))):
            axi = ax[i, j]
            for k, shape in enumerate(SHAPES):
                for frame, style in (("updated", "o-"), ("total", "s--")):
                    rs = [r for r in rows if r["compression"] == label
                          and r["shape"] == shape and r["frame"] == frame]
                    axi.loglog([r["h"] for r in rs], [r[key] for r in rs], style,
                               color=f"C{k}", ms=4, mfc="none" if frame == "total" else None,
                               label=f"{shape} ({frame})")
            for p, ls in ((1, ":"), (2, "-.")):
                axi.loglog(HS, [2e-2 * (h / HS[0]) ** p for h in HS], "k" + ls, lw=0.8,
                           label=f"slope {p}")
            axi.set_xlabel("h [m]")
            axi.set_xticks(HS, [f"1/{round(1 / h)}" for h in HS])
            axi.minorticks_off()
            axi.set_ylabel(name + (" [-, / rho g H]" if key != "displacement" else " [-]"))
            axi.set_title(f"{label} compression, {steps} load steps", fontsize=9)
            axi.set_ylim(1e-6, 1e-1)
            axi.grid(True, which="both", alpha=0.3)
    ax[0, 0].legend(fontsize=6, ncol=2)
    fig.suptitle("confined self-weight column: solid = updated frame, dashed = total frame "
                 "(where ugimp, cpgimp and cpdi1 coincide: the same reference domains)",
                 fontsize=10)
    fig.savefig(os.path.join(ROOT, "docs", "img", "column_strain.png"), dpi=100)


if __name__ == "__main__":
    main()
