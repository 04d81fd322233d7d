"""Convergence / work-precision study: one case over resolutions x shapes x particles per cell.

    python -m petscmpm.study -options_file options/mms_vibration_1d.opts \\
        --h 0.125,0.0625,0.03125 --shapes linear,ugimp --ppc 2 --ranks 2 --out docs/study/vib1d

Each run is ``mpiexec -n RANKS python -m petscmpm -options_file F -mpm_h h ... -mpm_summary``;
the study writes OUT.csv (one row a run), OUT_rates.csv (least-squares slopes of
log error vs log h per method) and OUT_error_vs_h.png, OUT_error_vs_time.png.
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

ERRORS = ("displacement_rms", "velocity_rms", "stress_rms")


def fitted_rate(h, err):
    """Least-squares slope of log(err) over log(h)."""
    h, err = np.asarray(h, float), np.asarray(err, float)
    keep = np.isfinite(err) & (err > 0)
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(h[keep]), np.log(err[keep]), 1)[0])


def run_one(opts_file, ranks, extra, python=sys.executable):
    """Summary dict of one run; a run that stops with a petscmpm error (blow-up, particle
    leaving the grid) is a result too: its errors are NaN and 'status' holds the message."""
    with tempfile.TemporaryDirectory() as tmp:
        summary = os.path.join(tmp, "summary.json")
        cmd = ["mpiexec", "-n", str(ranks), python, "-m", "petscmpm", "-options_file", opts_file,
               *extra, "-mpm_monitor", "0", "-mpm_summary", summary]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode == 0:
            with open(summary) as fh:
                s = json.load(fh)
            s["status"] = "ok"
            return s
        msg = [ln for ln in p.stdout.splitlines() if ln.startswith("petscmpm: error:")]
        if not msg:
            raise SystemExit(f"study: run crashed: {' '.join(cmd)}\n"
                             f"{p.stdout[-2000:]}{p.stderr[-2000:]}")
        nan = float("nan")
        return {"status": msg[0].removeprefix("petscmpm: error: "), "cells": nan,
                "particles": nan, "steps": nan, "ranks": ranks,
                "errors": dict.fromkeys(ERRORS, nan), "wall_time_s": nan,
                "loop_time_s": nan, "particle_steps_per_s": nan}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-options_file", "--options-file", dest="opts")
    ap.add_argument("--h", help="comma-separated cell sizes")
    ap.add_argument("--table", metavar="STEM",
                    help="instead: print the markdown table of a finished study STEM")
    ap.add_argument("--replot", metavar="STEM",
                    help="instead: redraw the figures of a finished study STEM")
    ap.add_argument("--shapes", default="linear", help="comma-separated -mpm_shape values")
    ap.add_argument("--ppc", default="2", help="comma-separated -mpm_ppc values")
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--set", action="append", default=[],
                    help="extra option for every run, as -name=value (repeatable)")
    ap.add_argument("--label", default="",
                    help="suffix of the method names (a variant, e.g. '+imls')")
    ap.add_argument("--merge", metavar="STEMS",
                    help="instead: draw the finished studies STEMS (comma-separated) in one "
                    "figure pair OUT_error_vs_*.png")
    ap.add_argument("--only", metavar="METHODS",
                    help="with --merge/--replot: draw only these methods (comma-separated)")
    ap.add_argument("--title", default="")
    ap.add_argument("--out", help="output stem (folder/name)")
    a = ap.parse_args(argv)
    if a.table:
        return print(markdown_table(a.table))
    if a.replot:
        return replot(a.replot, a.title, only=a.only)
    if a.merge:
        if not a.out:
            ap.error("--merge needs --out")
        return replot(a.merge, a.title, out=a.out, only=a.only)
    if not (a.opts and a.h and a.out):
        ap.error("-options_file, --h and --out are required (or --table STEM)")
    hs = [float(s) for s in a.h.split(",")]
    extra = []
    for s in a.set:
        k, _, v = s.partition("=")
        extra += [k if k.startswith("-") else "-" + k, v]
    rows = []
    for shape in a.shapes.split(","):
        for ppc in a.ppc.split(","):
            for h in hs:
                s = run_one(a.opts, a.ranks, [*extra, "-mpm_h", repr(h), "-mpm_shape", shape,
                                              "-mpm_ppc", ppc])
                row = {"method": shape + a.label, "cells": s["cells"], "ppc": int(ppc), "h": h,
                       "particles": s["particles"], "steps": s["steps"], "ranks": s["ranks"],
                       **{k: s["errors"][k] for k in ERRORS},
                       "wall_time_s": s["wall_time_s"], "loop_time_s": s["loop_time_s"],
                       "particle_steps_per_s": s["particle_steps_per_s"],
                       "status": s["status"]}
                rows.append(row)
                print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in row.items()), flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out + ".csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    groups = {}
    for r in rows:
        groups.setdefault((r["method"], r["ppc"]), []).append(r)
    rates = []
    for (method, ppc), rs in groups.items():
        rates.append({"method": method, "ppc": ppc,
                      **{f"rate_{k}": fitted_rate([r["h"] for r in rs], [r[k] for r in rs])
                         for k in ERRORS}})
    with open(a.out + "_rates.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rates[0]))
        w.writeheader()
        w.writerows(rates)
    for r in rates:
        print("rates", ", ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}"
                                 for k, v in r.items()))
    plot(groups, a.out, a.title)


def markdown_table(stem):
    """Rates, finest error and failures per method and ppc of the study STEM (its CSVs)."""
    with open(stem + ".csv") as fh:
        rows = list(csv.DictReader(fh))
    with open(stem + "_rates.csv") as fh:
        rates = {(r["method"], r["ppc"]): r for r in csv.DictReader(fh)}
    out = ["| method | ppc | rate: displacement | velocity | stress | displacement error at "
           "the finest h that ran | runs stopped |", "|---|---|---|---|---|---|---|"]

    def rate(v):
        return "—" if v in ("", "nan") else f"{float(v):.2f}"

    for (method, ppc), r in rates.items():
        mine = [x for x in rows if x["method"] == method and x["ppc"] == ppc]
        ok = [x for x in mine if x["status"] == "ok"]
        finest = min(ok, key=lambda x: float(x["h"])) if ok else None
        err = f"{float(finest['displacement_rms']):.3g} (h = {float(finest['h']):g})" \
            if finest else "—"
        stopped = len(mine) - len(ok)
        why = ""
        if stopped:
            first = next(x for x in mine if x["status"] != "ok")
            msg = first["status"]
            cut = min((i for i in (msg.find(":"), msg.find(";"), msg.find(" at step"))
                       if i > 0), default=len(msg))
            why = f" ({msg[:min(cut, 40)]})"
        out.append(f"| {method} | {ppc} | {rate(r['rate_displacement_rms'])} | "
                   f"{rate(r['rate_velocity_rms'])} | {rate(r['rate_stress_rms'])} | {err} | "
                   f"{stopped}/{len(mine)}{why} |")
    return "\n".join(out)


# the panels' columns: a family of related shapes each (a method's family is that of its
# shape, whatever its variant suffix, e.g. cpdi1+imls)
FAMILIES = (("linear hats", ("linear", "ddmp")), ("GIMP", ("ugimp", "cpgimp", "cpgimp_stretch")),
            ("CPDI", ("cpdi1", "cpdi2")), ("B-splines", ("bspline2", "bspline3")))
UNITS = {"displacement_rms": "displacement RMS error [m]",
         "velocity_rms": "velocity RMS error [m/s]", "stress_rms": "stress RMS error [Pa]"}


def _family(method):
    shape = method.split("+")[0]
    return next((name for name, members in FAMILIES if shape in members), "other")


def plot(groups, out, title):
    """Error against h and against the time-stepping wall time, as small multiples: a row
    per error, a column per shape family; within a panel a colour and marker per method and
    a line style per ppc (particles per cell per direction); the fitted rate in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    methods = list(dict.fromkeys(m for m, _ in groups))
    fams = [f for f, _ in FAMILIES + (("other", ()),) if any(_family(m) == f for m in methods)]
    ppcs = sorted({p for _, p in groups})
    style = {p: ("-", "--", ":", "-.")[i % 4] for i, p in enumerate(ppcs)}
    look = {}
    for f in fams:
        mine = [m for m in methods if _family(m) == f]
        for i, m in enumerate(mine):
            look[m] = (plt.cm.tab10(i % 10), "osd^v<>"[i % 7])
    for xkey, xlabel, suffix in (("h", "cell size h [m]", "error_vs_h"),
                                 ("loop_time_s", "time-stepping wall time [s]",
                                  "error_vs_time")):
        fig, axes = plt.subplots(len(ERRORS), len(fams), figsize=(3.6 * len(fams) + 0.6, 9),
                                 squeeze=False, sharex="row", sharey="row")
        for row, k in enumerate(ERRORS):
            for col, f in enumerate(fams):
                ax = axes[row, col]
                for (method, ppc), rs in groups.items():
                    rs = [r for r in rs if r["status"] == "ok"]
                    if _family(method) != f or not rs:
                        continue
                    x = [r[xkey] for r in rs]
                    y = [r[k] for r in rs]
                    lab = f"{method}, ppc {ppc}"
                    if xkey == "h" and len(x) > 1:
                        lab += f" (rate {fitted_rate(x, y):.2f})"
                    c, mk = look[method]
                    ax.loglog(x, y, style[ppc], marker=mk, color=c, ms=4, lw=1.1, label=lab)
                if xkey == "h":
                    x = np.array(sorted({r["h"] for rs in groups.values() for r in rs}))
                    y0 = np.nanmin([r[k] for rs in groups.values() for r in rs
                                    if r["h"] == x.max()] + [np.nan])
                    if np.isfinite(y0):
                        ax.loglog(x, y0 * (x / x.max()) ** 2, color="0.5", lw=0.6,
                                  label="slope 2")
                if row == 0:
                    ax.set_title(f)
                if row == len(ERRORS) - 1:
                    ax.set_xlabel(xlabel)
                if col == 0:
                    ax.set_ylabel(UNITS[k])
                ax.grid(True, which="both", alpha=0.3)
                ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
                if xkey == "h":  # the study's cell sizes as plain numbers
                    hs = sorted({r["h"] for rs in groups.values() for r in rs})
                    ax.set_xticks(hs, [f"{v:g}" for v in hs])
                ax.tick_params(axis="x", labelsize=7)
                if not any(r["status"] == "ok" for (m, _), rs in groups.items()
                           if _family(m) == f for r in rs):
                    ax.text(0.5, 0.5, "no run finished\n(see the table)", ha="center",
                            va="center", transform=ax.transAxes, fontsize=8, color="0.4")
                if row == len(ERRORS) - 1:
                    hl = axes[0, col].get_legend_handles_labels()
                    if hl[0]:
                        ax.legend(*hl, fontsize=6.5, loc="upper center", ncol=1,
                                  bbox_to_anchor=(0.5, -0.28), frameon=False)
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(f"{out}_{suffix}.png", dpi=100, bbox_inches="tight")
        plt.close(fig)


def replot(stems, title="", out=None, only=None):
    """Redraw the figures of finished studies from STEM.csv (comma-separated stems: one
    figure with all of them, written to ``out``, default the single stem); ``only``: the
    comma-separated methods to draw."""
    rows = []
    for stem in stems.split(","):
        with open(stem + ".csv") as fh:
            rows += list(csv.DictReader(fh))
    if only:
        keep = set(only.split(","))
        rows = [r for r in rows if r["method"] in keep]
    groups = {}
    for r in rows:
        r = {k: (v if k in ("method", "status") else float(v)) for k, v in r.items()}
        r["ppc"] = int(r["ppc"])
        groups.setdefault((r["method"], r["ppc"]), []).append(r)
    plot(groups, out or stems, title)


if __name__ == "__main__":
    main()
