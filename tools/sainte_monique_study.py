"""The Sainte-Monique studies of docs/sainte_monique.md on the small scene
(options/sainte_monique_small.opts): the reference run with snapshots, the stiff clay, the
strain-rate parameter with and without the 1979 debris barrier, the regularisation, the
time step, the algorithmic damping and the null-space filter, and the grid.

    .venv/bin/python tools/sainte_monique_study.py --ranks 1                # every variant
    .venv/bin/python tools/sainte_monique_study.py --only ref,st1 --ranks 2
    .venv/bin/python tools/sainte_monique_study.py --redraw
    .venv/bin/python tools/sainte_monique_study.py --snapshot out/sainte_monique/full_h1/full \
        --png docs/img/sainte_monique_full_h1.png --xmin -100

A variant is stage 2 (options/sainte_monique_undrained.opts) with some options replaced,
dropped or added, plus base options on the command line (the grid, the barrier body).
Writes out/sainte_monique/<variant>.{json,csv,h5,xdmf,log}, docs/study/sainte_monique.csv
and the figures docs/img/sainte_monique_*.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "out", "sainte_monique")
STAGE2 = os.path.join(ROOT, "options", "sainte_monique_undrained.opts")

# The 1979 debris on the river flat (options/sainte_monique_barrier.opts, which says why).
BARRIER = ["-scene_bodies", "clay,crust,barrier",
           "-body_barrier_geometry", "polygon:143,10,190,10,186,14,147,14",
           "-body_barrier_density", "1631", "-body_barrier_material", "mohr_coulomb",
           "-body_barrier_E", "1e7", "-body_barrier_nu", "0.3", "-body_barrier_mc_c", "1e4",
           "-body_barrier_mc_phi", "30", "-body_barrier_mc_psi", "0",
           "-landslide_bodies", "clay,crust"]
SNAPSHOTS = ["-mpm_output_fields", "v,stress,plastic_shear_strain,X0",
             "-mpm_output_interval", "2500"]


def variant(name):
    """(stage-2 options to set {name: value or None to drop}, base command-line options,
    final time) of a named variant."""
    v = {"ref": ({}, []),
         "st1": ({"body_clay_tresca_sensitivity": "1", "body_clay_tresca_xi95": None,
                  "body_clay_tresca_band_thickness": None}, []),
         "beta0": ({"body_clay_tresca_beta": "0", "body_clay_tresca_rate_ref": None}, []),
         "beta0.06": ({"body_clay_tresca_beta": "0.06"}, []),
         "noexc": ({"scene_excavation": None, "mpm_final_time": "6"}, []),
         "noreg": ({"body_clay_tresca_band_thickness": None}, []),
         "filter": ({"mpm_filter": "nullspace"}, []),
         "filter_stress": ({"mpm_filter": "nullspace", "mpm_filter_field": "stress"}, []),
         "filter_stress_shape": ({"mpm_filter": "nullspace", "mpm_filter_field": "stress",
                                  "mpm_filter_mapping": "shape"}, []),
         "rho1": ({"mpm_genalpha_rho_b": "1"}, []),
         "cfl0.2": ({"mpm_cfl": "0.2"}, []),
         "h1": ({}, ["-mpm_h", "1"]),
         "h1_noreg": ({"body_clay_tresca_band_thickness": None}, ["-mpm_h", "1"])}
    for beta in ("0", "0.06", "0.17"):
        stage, base = v["ref"] if beta == "0.17" else v[f"beta{beta}"]
        v[f"barrier_beta{beta}"] = (stage, BARRIER)
    if name not in v:
        raise SystemExit(f"sainte_monique_study: unknown variant {name!r}; known: "
                         + ",".join(v))
    return v[name]


VARIANTS = ("ref", "noexc", "st1", "beta0", "beta0.06", "barrier_beta0", "barrier_beta0.06",
            "barrier_beta0.17", "noreg", "filter", "filter_stress",
            "filter_stress_shape", "rho1", "cfl0.2", "h1",
            "h1_noreg")


def stage_file(name, settings):
    """Stage 2 with ``settings`` applied, written to out/sainte_monique/<name>_stage2.opts."""
    lines, seen = [], set()
    with open(STAGE2) as fh:
        for ln in fh:
            key = ln.split()[0][1:] if ln.startswith("-") else None
            if key in settings:
                seen.add(key)
                if settings[key] is not None:
                    lines.append(f"-{key} {settings[key]}\n")
            else:
                lines.append(ln)
    lines += [f"-{k} {val}\n" for k, val in settings.items() if k not in seen and val]
    path = os.path.join(OUT, f"{name}_stage2.opts")
    with open(path, "w") as fh:
        fh.writelines(lines)
    return path


def done(stem):
    """Whether the run of ``stem`` finished every stage (each stage writes the summary)."""
    if not os.path.exists(stem + ".json"):
        return False
    with open(stem + ".json") as fh:
        return "stages" in json.load(fh)


def run(name, a):
    stem = os.path.join(OUT, name)
    if done(stem) and not a.force:
        return
    settings, base = variant(name)
    stage = stage_file(name, settings)
    drained = os.path.join(ROOT, "options", "sainte_monique_drained.opts")
    extra = SNAPSHOTS + ["-mpm_output", stem] if name in ("ref", "filter_stress") else []
    cmd = ["mpiexec", "-n", str(a.ranks), sys.executable, "-m", "petscmpm", "-options_file",
           os.path.join(ROOT, "options", "sainte_monique_small.opts"), *base, *extra,
           "-mpm_stages", f"{drained},{stage}", "-landslide_history", stem + ".csv",
           "-mpm_summary", stem + ".json", "-mpm_monitor_seconds", "60"]
    t0 = time.time()
    with open(stem + ".log", "w") as log:
        p = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, text=True)
    with open(stem + ".log") as fh:
        last = fh.read().strip().splitlines()[-1]
    print(f"{name}: rc {p.returncode}, {time.time() - t0:.0f} s: {last}", flush=True)


def load():
    rows = {}
    for name in VARIANTS:
        stem = os.path.join(OUT, name)
        if not os.path.exists(stem + ".json"):
            continue
        with open(stem + ".json") as fh:
            s = json.load(fh)
        if "stages" not in s and s.get("status") != "failed":
            continue  # stage 1's summary of a run still going
        with open(stem + ".csv") as fh:
            hist = list(csv.DictReader(fh))
        rows[name] = (s, hist)
    return rows


AT = (10.0, 20.0)  # s after the erosion: before the debris meets the far wall


def table(rows):
    keys = ("retrogression_m", "runout_m", "peak_velocity", "peak_particle_speed",
            "time_at_rest_s", "stress_oscillation_pa", "tension_share")
    os.makedirs(os.path.join(ROOT, "docs", "study"), exist_ok=True)
    path = os.path.join(ROOT, "docs", "study", "sainte_monique.csv")
    with open(path, "w") as fh:
        fh.write("variant,status,final_time_s,steps,particles,wall_s," + ",".join(keys)
                 + "," + ",".join(f"{q}_{t:g}s_m" for t in AT for q in ("retrogression",
                                                                         "runout")) + "\n")
        for name, (s, hist) in rows.items():
            ls = s["landslide"]
            at = []
            for t in AT:  # the history row at t after the erosion, if the run got there
                t_abs = ls["reference_time_s"] + t
                row = min(hist, key=lambda r: abs(float(r["time"]) - t_abs))
                ok = abs(float(row["time"]) - t_abs) < 0.01
                at += [f"{float(row[q]):.4g}" if ok else "" for q in ("retrogression",
                                                                      "runout")]
            fh.write(",".join([name, s["status"], f"{s['final_time']:.4g}", str(s["steps"]),
                               str(s["particles"]), f"{s['wall_time_s']:.0f}"]
                              + [f"{ls[k]:.4g}" if ls[k] is not None else "" for k in keys]
                              + at) + "\n")
    print(f"wrote {path}")


def draw(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    img = os.path.join(ROOT, "docs", "img")
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for name in ("ref", "st1", "beta0", "barrier_beta0.17", "noreg", "cfl0.2", "h1",
                 "h1_noreg"):
        if name in rows:
            s, hist = rows[name]
            t0 = s["landslide"]["reference_time_s"]
            hist = [r for r in hist if float(r["time"]) > t0]  # stage 2 only
            t = [float(r["time"]) - t0 for r in hist]
            ax[0].plot(t, [float(r["moving_speed"]) for r in hist], label=name, lw=1)
            ax[1].plot(t, [float(r["retrogression"]) for r in hist], label=name, lw=1)
    ax[0].set_ylabel("moving-mass speed [m/s]")
    ax[0].set_ylim(0, 12)  # h = 1 m ends in a run-away particle
    ax[1].set_ylabel("retrogression [m]")
    for a in ax:
        a.set_xlabel("time after the erosion [s]")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(img, "sainte_monique_history.png"), dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for tag, fmt in (("", "o-"), ("barrier_", "s--")):
        pts = [(b, rows[f"{tag}beta{b:g}" if tag or b != 0.17 else "ref"][0])
               for b in (0.0, 0.06, 0.17)
               if (f"{tag}beta{b:g}" if tag or b != 0.17 else "ref") in rows]
        if pts:
            ax.plot([p[0] for p in pts], [p[1]["landslide"]["retrogression_m"] for p in pts],
                    fmt, label="with barrier" if tag else "without barrier")
    ax.set_xlabel("strain-rate parameter beta")
    ax.set_ylabel("retrogression [m]")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(img, "sainte_monique_beta.png"), dpi=110)
    plt.close(fig)
    if "ref" in rows:
        snapshots(os.path.join(OUT, "ref.h5"), os.path.join(img, "sainte_monique_snapshots.png"),
                  rows["ref"][0]["landslide"]["reference_time_s"])


def snapshots(h5, png, t_ref, times=(5.0, 10.0, 20.0, 30.0, 40.0), xmin=0.0):
    """The seed's Fig. 41-42: plastic shear strain and speed at times after the erosion."""
    import h5py
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with h5py.File(h5, "r") as f:
        groups = [f["particles"][k] for k in sorted(f["particles"])]
        have = np.array([g.attrs["time"] - t_ref for g in groups])
        pick = sorted({int(np.argmin(abs(have - t))) for t in times})
        fig, ax = plt.subplots(len(pick), 2, figsize=(12, 1.55 * len(pick) + 0.6),
                               squeeze=False)
        for row, k in enumerate(pick):
            g = groups[k]
            x = g["points"][:]
            xi = g["plastic_shear_strain"][:].ravel()
            sp = np.hypot(*g["v"][:, :2].T)
            s = max(1.0, 1.5e4 / len(x))
            a0 = ax[row, 0].scatter(x[:, 0], x[:, 1], c=np.log10(np.maximum(xi, 1e-4)), s=s,
                                    cmap="magma_r", vmin=-3, vmax=1)
            a1 = ax[row, 1].scatter(x[:, 0], x[:, 1], c=sp, s=s, cmap="viridis", vmin=0,
                                    vmax=5)
            for a in ax[row]:
                a.set_aspect("equal")
                a.set_xlim(xmin, 240)
                a.set_ylim(0, 30)
                a.set_ylabel(f"t = {have[k]:.0f} s")
        ax[0, 0].set_title("plastic shear strain xi (log10)")
        ax[0, 1].set_title("speed [m/s]")
        fig.colorbar(a0, ax=ax[:, 0], shrink=0.6)
        fig.colorbar(a1, ax=ax[:, 1], shrink=0.6)
        fig.savefig(png, dpi=100)
        plt.close(fig)
    print(f"wrote {png}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(VARIANTS))
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--redraw", action="store_true")
    ap.add_argument("--snapshot", metavar="STEM", help="only draw the snapshots of the run "
                    "that wrote STEM.h5 and STEM.json (e.g. a full-scene run) into --png")
    ap.add_argument("--png", default="")
    ap.add_argument("--xmin", type=float, default=0.0)
    a = ap.parse_args()
    if a.snapshot:
        with open(a.snapshot + ".json") as fh:
            t_ref = json.load(fh)["landslide"]["reference_time_s"]
        snapshots(a.snapshot + ".h5", a.png, t_ref, times=(5.0, 15.0, 20.0, 30.0, 37.0),
                  xmin=a.xmin)
        return
    os.makedirs(OUT, exist_ok=True)
    if not a.redraw:
        for name in a.only.split(","):
            run(name, a)
    rows = load()
    table(rows)
    draw(rows)


if __name__ == "__main__":
    main()
