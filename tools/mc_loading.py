"""Seed §4.1.3 (Fig. 57-59): velocity noise of a suddenly loaded Mohr-Coulomb soil with
uGIMP + FLIP and with generalized-alpha.  Runs options/mc_loading.opts with both steppers,
then reads the particle velocities of every snapshot and reports the peak speed in the band
next to the base (y < 0.1 m), which the P wave (front c_p t deep) has not reached: any
velocity there is spurious.  Writes docs/img/mc_loading.png and docs/study/mc_loading.csv.

    .venv/bin/python tools/mc_loading.py [--ranks 2]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import subprocess
import sys

import h5py
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OPTS = "options/mc_loading.opts"
RUNS = {"uGIMP + FLIP": ["-mpm_stepper", "explicit"],
        "uGIMP + generalized-alpha": ["-mpm_stepper", "genalpha"]}
E, NU, RHO, DEPTH, BAND = 1e7, 0.3, 1800.0, 1.0, 0.1


def run(label, extra, ranks, out):
    stem = os.path.join(out, "mc_loading_" + ("flip" if "FLIP" in label else "genalpha"))
    for ext in (".h5", ".xdmf"):
        if os.path.exists(stem + ext):
            os.remove(stem + ext)
    cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file",
           OPTS, "-mpm_output", stem, "-mpm_output_interval", "1", *extra]
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    rows = []
    with h5py.File(os.path.join(ROOT, stem + ".h5"), "r") as f:
        grp = f["particles"]
        keys = sorted(grp)
        for k in keys:
            x = grp[k]["points"][:, :2]
            v = grp[k]["v"][:, :2]
            speed = np.hypot(v[:, 0], v[:, 1])
            band = x[:, 1] < BAND
            rows.append((float(grp[k].attrs["time"]), float(speed[band].max()),
                         float(speed.max())))
        last = grp[keys[-1]]
        snap = (last["points"][:, :2], np.hypot(*last["v"][:, :2].T))
    return np.array(rows), snap


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default="out")
    args = ap.parse_args()
    os.makedirs(os.path.join(ROOT, args.out), exist_ok=True)
    # P-wave speed of the plane-strain elastic soil: c_p = sqrt(M / rho)
    M = E * (1 - NU) / ((1 + NU) * (1 - 2 * NU))
    cp = math.sqrt(M / RHO)
    results = {label: run(label, extra, args.ranks, args.out) for label, extra in RUNS.items()}
    t_end = results["uGIMP + FLIP"][0][-1, 0]
    print(f"c_p = {cp:.2f} m/s: front at {cp * t_end:.3f} m depth at t = {t_end:g} s "
          f"(base at {DEPTH} m; band y < {BAND} m)")
    peak_phys = 1e3 / (RHO * cp)  # plane-wave particle velocity sigma / (rho c_p)
    with open(os.path.join(ROOT, "docs/study/mc_loading.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "time", "peak_speed_base_band", "peak_speed"])
        for label, (rows, _) in results.items():
            for t, vb, vmax in rows:
                w.writerow([label, t, vb, vmax])
            print(f"{label:28s} peak |v| near the base {rows[:, 1].max():.3e} m/s "
                  f"({rows[:, 1].max() / peak_phys:.2e} of sigma/(rho c_p) = "
                  f"{peak_phys:.2e}); peak |v| anywhere {rows[:, 2].max():.3e} m/s")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8), gridspec_kw={"width_ratios": [1, 1, 0.9]})
    vmax = max(s[1].max() for _, s in results.values())
    for ax, (label, (_, (x, sp))) in zip(axes[:2], results.items(), strict=True):
        sc = ax.scatter(x[:, 0], x[:, 1], c=sp, s=1.2, cmap="turbo", vmin=0, vmax=vmax)
        ax.axhline(DEPTH - cp * t_end, color="w", lw=0.8, ls="--")
        ax.axhline(BAND, color="k", lw=0.6, ls=":")
        ax.set_aspect("equal")
        ax.set_title(f"{label}\n|v| at t = {t_end:g} s", fontsize=9)
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    fig.colorbar(sc, ax=axes[:2], label="|v| [m/s]", shrink=0.85)
    for label, (rows, _) in results.items():
        axes[2].semilogy(rows[:, 0] * 1e3, np.maximum(rows[:, 1], 1e-16), label=label)
    axes[2].set_xlabel("t [ms]")
    axes[2].set_ylabel(f"peak |v| at y < {BAND} m [m/s]")
    axes[2].legend(fontsize=8)
    axes[2].set_title("spurious velocity near the base")
    fig.savefig(os.path.join(ROOT, "docs/img/mc_loading.png"), dpi=110, bbox_inches="tight")
    print("wrote docs/img/mc_loading.png, docs/study/mc_loading.csv")


if __name__ == "__main__":
    main()
