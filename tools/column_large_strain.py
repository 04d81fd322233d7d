"""Issue 18 study: the confined self-weight column at 6.8 % and 25 % compression, every
shape, four grids; raw and recovered (double-mapped) stress errors and the displacement
error.  Writes docs/study/column_strain.csv and docs/img/column_strain.png.

    .venv/bin/python tools/column_large_strain.py [--ranks 2] [--load-steps 4,10]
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
    ap.add_argument("--load-steps", default="1,4,10")
    a = ap.parse_args()
    rows = []
    for label, opts in CASES.items():
        for steps in a.load_steps.split(","):
            for shape in SHAPES:
                for h in HS:
                    s = run(opts, shape, h, a.ranks, ["-mpm_load_steps", steps])
                    e = s["errors"] if s else {}
                    row = {"compression": label, "load_steps": int(steps), "shape": shape,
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

    steps = max(r["load_steps"] for r in rows)
    fig, ax = plt.subplots(2, 3, figsize=(13, 7), layout="constrained")
    for i, label in enumerate(CASES):
        for j, (key, name) in enumerate((("stress", "particle stress error"),
                                         ("stress_recovered", "recovered stress error"),
                                         ("displacement", "displacement error (rms / |u_top|)"))):
            axi = ax[i, j]
            for k, shape in enumerate(SHAPES):
                rs = [r for r in rows if r["compression"] == label and r["shape"] == shape
                      and r["load_steps"] == steps]
                axi.loglog([r["h"] for r in rs], [r[key] for r in rs], "o-",
                           color=f"C{k}", label=shape)
            axi.loglog(HS, [0.5 * HS[0] ** -1 * h * (ax[i, j].get_ylim()[1] * 0.3)
                            for h in HS], "k:", lw=0.8, label="slope 1")
            axi.set_xlabel("h [m]")
            axi.set_ylabel(name + (" [-, / rho g H]" if key != "displacement" else " [-]"))
            axi.set_title(f"{label} compression, {steps} load steps", fontsize=9)
            axi.grid(True, which="both", alpha=0.3)
    ax[0, 0].legend(fontsize=8)
    fig.savefig(os.path.join(ROOT, "docs", "img", "column_strain.png"), dpi=100)


if __name__ == "__main__":
    main()
