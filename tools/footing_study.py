"""Issue 13 study: strip footings against the closed forms.  Runs options/footing_tresca.opts
at h = B/15, B/21, B/31 with node, cell and no anti-locking, and options/footing_mc.opts
associated (psi = 30 deg) and non-associated (psi = 0), all explicit on --ranks ranks;
writes docs/study/footing.csv (one row per run: limit pressure, ratio to the closed form,
wall time) and docs/img/footing_curves.png (load-settlement curves with the closed forms)
and docs/img/footing_convergence.png (the Tresca limit pressure against h).

    .venv/bin/python tools/footing_study.py [--ranks 2] [--only tresca|mc]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRESCA = [(n, al) for al in ("node", "cell", "none") for n in (15, 21, 31)]
MC = [("associated", ["-body_soil_mc_psi", "30"]), ("psi = 0", ["-body_soil_mc_psi", "0"])]


def run(opts, extra, ranks):
    with tempfile.TemporaryDirectory() as d:
        js, cv = os.path.join(d, "s.json"), os.path.join(d, "c.csv")
        cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file",
               opts, *extra, "-mpm_summary", js,
               "-footing_curve_file", cv]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        curve = np.loadtxt(cv, delimiter=",", skiprows=1, ndmin=2) if os.path.exists(cv) \
            else np.zeros((0, 4))
        summ = json.load(open(js)) if os.path.exists(js) else None
        said = (p.stdout + p.stderr).strip().splitlines()
        err = said[-1] if p.returncode and said else ""
        return summ, curve, wall, err


def _row(material, label, al, summ, curve, wall, err):
    f = summ["footing"] if summ else {}
    return [material, label, al, f.get("limit_pressure"), f.get("analytic_pressure"),
            f.get("ratio"), float(curve[:, 2].max()) if curve.size else 0.0, wall, err]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--only", choices=("tresca", "mc"), default=None)
    args = ap.parse_args()
    rows, curves = [], {}
    if args.only in (None, "tresca"):
        for n, al in TRESCA:
            extra = ["-mpm_h", repr(1.0 / n), "-mpm_antilocking", al]
            summ, curve, wall, err = run("options/footing_tresca.opts", extra, args.ranks)
            rows.append(_row("tresca", f"B/h = {n}", al, summ, curve, wall, err))
            curves[("tresca", n, al)] = curve
            print(rows[-1], flush=True)
    if args.only in (None, "mc"):
        for label, extra in MC:
            summ, curve, wall, err = run("options/footing_mc.opts", extra, args.ranks)
            rows.append(_row("mohr_coulomb", label, "none (ppc 1)", summ, curve, wall, err))
            curves[("mc", label)] = curve
            print(rows[-1], flush=True)
    out = os.path.join(ROOT, "docs/study/footing.csv")
    old = []
    if args.only and os.path.exists(out):  # keep the other half's rows
        with open(out) as fh:
            old = [r for r in list(csv.reader(fh))[1:] if r[0] != rows[0][0]]
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["material", "run", "antilocking", "limit_pressure", "analytic_pressure",
                    "ratio", "max_settlement_over_B", "wall_s", "error"])
        w.writerows(old + rows)
    _figures(curves, rows)


def _decorate(ax, closed_form, label, ylabel, title):
    """A load-settlement panel: the closed form, the plateau window, labels."""
    ax.axhline(closed_form, color="k", ls="--", lw=0.8, label=label)
    ax.axvspan(0.10, 0.15, color="0.9")
    ax.set_xlabel("settlement / B")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)


def _figures(curves, rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if any(k[0] == "tresca" for k in curves):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        qa = 51415.9
        for (kind, *rest), c in curves.items():
            if kind != "tresca" or not c.size:
                continue
            n, al = rest
            if al == "node" or n == 21:
                axes[0].plot(c[:, 2], c[:, 3] / qa, lw=0.8, label=f"B/h = {n}, {al}")
        _decorate(axes[0], 1.0, "Prandtl (2 + π) s_u", "q / ((2 + π) s_u)",
                  "Tresca, smooth footing")
        axes[0].set_ylim(0, 1.6)
        for k, (_, label, _, _, _, _, _, _, _) in enumerate(r for r in rows if r[0] ==
                                                            "mohr_coulomb"):
            c = curves[("mc", label)]
            if c.size:
                axes[1].plot(c[:, 2], c[:, 3] / 1e3, lw=0.8, label=label.replace("psi", "ψ")
                             if k else "ψ = φ (associated)")
        _decorate(axes[1], 150.7, "c N_c = 150.7 kPa", "q [kPa]",
                  "Mohr-Coulomb c = 5 kPa, φ = 30°")
        fig.tight_layout()
        fig.savefig(os.path.join(ROOT, "docs/img/footing_curves.png"), dpi=110)
        fig, ax = plt.subplots(figsize=(5, 4))
        for al in ("node", "cell", "none"):
            pts = [(float(r[1].split("=")[1]), r[5]) for r in rows
                   if r[0] == "tresca" and r[2] == al and r[5] is not None]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, [100 * (v - 1) for v in y], "o-", label=f"anti-locking {al}")
        ax.axhline(0, color="k", lw=0.6)
        ax.axhspan(-5, 5, color="0.92")
        ax.set_xlabel("B / h")
        ax.set_ylabel("limit pressure error vs Prandtl [%]")
        ax.set_title("Tresca footing: mean q over settlement/B 0.10-0.15")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(os.path.join(ROOT, "docs/img/footing_convergence.png"), dpi=110)


if __name__ == "__main__":
    main()
