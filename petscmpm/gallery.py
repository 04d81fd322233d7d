"""Figures of the docs that need several runs (not a test).

    python -m petscmpm.gallery time-integration --ranks 2 --out docs/img

    python -m petscmpm.gallery nullspace --ranks 2 --out docs/img

    python -m petscmpm.gallery vortex --ranks 2 --out docs/img

    python -m petscmpm.gallery cut --ranks 2 --out docs/img

    python -m petscmpm.gallery slope --ranks 2 --out docs/img

time-integration: impact bar stress profiles at t = 0.75 L/c and energy histories, and
colliding-disk energy histories, for FLIP, PIC, XPIC(2), APIC and generalized-alpha (both
strain variants); prints the numbers quoted in docs/time-integration.md.
nullspace: strain along the bar of the 1D wave (options/wave_1d.opts) at t = 5 ms for FLIP,
PIC, both with the null-space filter, and 1 point per cell (the seed's Fig. 66-70), for
linear, uGIMP and DDMP; prints the noise measures quoted in docs/nullspace.md.
vortex: the generalized vortex at A = 1 rad, h = 0.125 m (options/mms_vortex.opts, the
seed's Fig. 97-98) at t = 1 s for linear MPM (its last output before the blow-up), uGIMP,
CPDI1 and CPDI2, coloured by the radial drift |x| - |X|; prints the errors quoted in
docs/cases.md.
cut: the vertical cut in Tresca clay (options/vertical_cut.opts) at t = 3 s for stability
numbers N = rho g H / s_u of 3, 4.5 and 6, coloured by the accumulated plastic shear
strain; prints the displacements quoted in docs/cases.md.
slope: the two-stage slope of options/scene_slope.opts (bodies, the stress after the
implicit gravity loading, the run-out after the toe excavation) and the K0 stress of the
same slope against gravity loading; prints the numbers quoted in docs/scenes.md.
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

SCHEMES = {
    "FLIP": [],
    "PIC": ["-mpm_velocity_update", "pic"],
    "XPIC(2)": ["-mpm_velocity_update", "xpic", "-mpm_xpic_order", "2"],
    "APIC": ["-mpm_velocity_update", "apic"],
    "gen-alpha": ["-mpm_stepper", "genalpha"],
    "gen-alpha (seed strain)": ["-mpm_stepper", "genalpha", "-mpm_genalpha_strain", "velocity"],
}


def run(opts, extra, ranks, tmp, tag, fields="stress"):
    stem = os.path.join(tmp, tag)
    cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file", opts,
           *extra, "-mpm_monitor", "0", "-mpm_summary", stem + ".json",
           "-mpm_energy_file", stem + ".csv", "-mpm_energy_interval", "10",
           "-mpm_output", stem, "-mpm_output_fields", fields]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode:
        return None
    with open(stem + ".json") as fh:
        summary = json.load(fh)
    with open(stem + ".csv") as fh:
        series = {k: np.array([float(r[k]) for r in rows])
                  for rows in [list(csv.DictReader(fh))] for k in rows[0]}
    return summary, series, stem + ".h5"


def last_particles(h5name, field):
    import h5py

    with h5py.File(h5name, "r") as f:
        g = f["particles"][sorted(f["particles"])[-1]]
        return g["points"][:, 0], g[field][:]


def time_integration(a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(a.out, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
        fe, ae = plt.subplots(figsize=(8, 4))
        for dt, ax in zip(("1e-6", "1e-5"), axes, strict=True):
            x = np.linspace(0, 1, 2001)
            ax.plot(x, np.where((x > 0.25) & (x < 0.75), -1.0, 0.0), "k-", lw=1.2,
                    label="analytic")
            for name, extra in SCHEMES.items():
                res = run("options/impact_bar.opts", [*extra, "-mpm_dt", dt], a.ranks, tmp,
                          f"bar_{len(extra)}_{dt}_{name[:4]}")
                if res is None:
                    print(f"impact bar dt={dt} {name}: failed")
                    continue
                s, ser, h5 = res
                xp, sp = last_particles(h5, "stress")
                o = np.argsort(xp)
                ax.plot(xp[o], sp[o], lw=0.8, label=name)
                err = s["errors"]
                print(f"impact bar dt={dt} {name}: overshoot {err['stress_overshoot']:.3g}, "
                      f"stress rms {err['stress_rms']:.3g}, energy drift after release "
                      f"{err['energy_drift_after_release']:.2e}")
                if dt == "1e-6":
                    ae.plot(ser["time"], ser["kinetic"] + ser["strain"], lw=0.9, label=name)
            ax.set_ylabel("stress [Pa]")
            ax.set_title(f"impact bar, t = 0.75 L/c, dt = {dt} s "
                         f"({float(dt) * 100 / 0.002:.2g} h/c)")
            ax.legend(fontsize=7, ncol=2)
        axes[-1].set_xlabel("x [m]")
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "impact_bar_stress.png"), dpi=110)
        ae.axvline(0.005, color="k", lw=0.6, ls=":")
        ae.set_xlabel("time [s]")
        ae.set_ylabel("kinetic + strain energy [J]")
        ae.set_title("impact bar, dt = 0.05 h/c (release at 0.005 s)")
        ae.legend(fontsize=7)
        fe.tight_layout()
        fe.savefig(os.path.join(a.out, "impact_bar_energy.png"), dpi=110)

        fig, axes = plt.subplots(1, 3, figsize=(14, 4))
        for name, extra in SCHEMES.items():
            extra = [*extra, *(["-mpm_shape", "ugimp"] if name == "APIC" else [])]
            res = run("options/colliding_disks.opts", extra, a.ranks, tmp,
                      f"disks_{name[:4]}_{len(extra)}", fields="v")
            if res is None:
                print(f"colliding disks {name}: failed")
                continue
            s, ser, _ = res
            for ax, k in zip(axes, ("kinetic", "strain", "total"), strict=True):
                ax.plot(ser["time"], ser[k], lw=0.9, label=name)
            loss = 1 - ser["total"][-1] / ser["total"][0]
            print(f"colliding disks {name}: total energy loss at 3.5 s {loss:.3f}, "
                  f"|momentum| {np.abs(s['momentum']['linear']).max():.2e}, disk velocity "
                  f"{s['errors']['disk_velocity'][0]}")
        for ax, k in zip(axes, ("kinetic", "strain", "total"), strict=True):
            ax.set_title(f"colliding disks: {k} energy")
            ax.set_xlabel("time [s]")
            ax.set_ylabel("J")
            ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "colliding_disks_energy.png"), dpi=110)


WAVE_VARIANTS = {
    "FLIP, 2 ppc": ["-mpm_filter", "none"],
    "PIC, 2 ppc": ["-mpm_filter", "none", "-mpm_velocity_update", "pic"],
    "FLIP + filter, 2 ppc": [],
    "PIC + filter, 2 ppc": ["-mpm_velocity_update", "pic"],
    "FLIP, 1 ppc": ["-mpm_filter", "none", "-mpm_ppc", "1"],
}


def nullspace(a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(a.out, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for shape in ("linear", "ugimp", "ddmp"):
            fig, axes = plt.subplots(len(WAVE_VARIANTS), 1, figsize=(9, 11), sharex=True)
            for ax, (name, extra) in zip(axes, WAVE_VARIANTS.items(), strict=True):
                res = run("options/wave_1d.opts", [*extra, "-mpm_shape", shape], a.ranks, tmp,
                          f"wave_{shape}_{len(extra)}_{name[:3]}", fields="strain,X0")
                if res is None:
                    print(f"wave {shape} {name}: failed")
                    continue
                s, _, h5 = res
                X = np.ravel(last_particles(h5, "X0")[1])
                eps = np.ravel(last_particles(h5, "strain")[1])
                o = np.argsort(X)
                xe = np.linspace(0.0, 2.0, 4001)
                c, A, t = 100.0, 1e-3, s["final_time"]
                ex = -50 * A * ((xe - 1 - c * t) * np.exp(-50 * (xe - 1 - c * t) ** 2)
                                + (xe - 1 + c * t) * np.exp(-50 * (xe - 1 + c * t) ** 2))
                ax.plot(xe, ex, "k-", lw=1.0, label="analytic (eq. 116)")
                ax.plot(X[o], eps[o], ".", ms=2.0, label=name)
                err = s["errors"]
                ax.set_title(f"{shape}, {name}: noise rms {err['strain_noise_rms']:.2e}, "
                             f"strain rms {err['strain_rms']:.2e}", fontsize=9)
                ax.set_ylabel("strain")
                ax.set_xlim(0.2, 1.8)
                ax.legend(fontsize=7, loc="upper right")
                print(f"wave {shape} {name}: strain_noise_rms {err['strain_noise_rms']:.3e}, "
                      f"strain_rms {err['strain_rms']:.3e}, loop {s['loop_time_s']:.3f} s")
            axes[-1].set_xlabel("x [m]")
            fig.tight_layout()
            fig.savefig(os.path.join(a.out, f"wave_1d_{shape}.png"), dpi=100)


VORTEX_SHAPES = {"linear": [], "ugimp": [], "cpdi1": ["-mpm_cpdi_reach", "4"],
                 "cpdi2": ["-mpm_cpdi_reach", "4"]}


def vortex(a):
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(a.out, exist_ok=True)
    fig, axes = plt.subplots(1, len(VORTEX_SHAPES), figsize=(4.0 * len(VORTEX_SHAPES), 4.3),
                             layout="constrained")
    with tempfile.TemporaryDirectory() as tmp:
        for ax, (shape, extra) in zip(axes, VORTEX_SHAPES.items(), strict=True):
            stem = os.path.join(tmp, shape)
            cmd = ["mpiexec", "-n", str(a.ranks), sys.executable, "-m", "petscmpm",
                   "-options_file", "options/mms_vortex.opts", "-mpm_shape", shape, *extra,
                   "-mpm_monitor", "0", "-mpm_summary", stem + ".json", "-mpm_output", stem,
                   "-mpm_output_fields", "X0", "-mpm_output_interval", "2"]
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode:  # a blow-up: show the last output written before it
                last = (p.stdout + p.stderr).strip().splitlines()[-1]
                note = "blow-up" + (last[last.find(" at step"):] if " at step" in last else "")
            else:
                with open(stem + ".json") as fh:
                    e = json.load(fh)["errors"]
                note = (f"integrity {e['ring_integrity']:.3f}, band {e['ring_band']:.3f}, "
                        f"u rms {e['displacement_rms']:.2f} m")
            print(f"vortex {shape}: {note}")
            with h5py.File(stem + ".h5", "r") as f:
                key = sorted(f["particles"])[-1]
                g = f["particles"][key]
                x, X = g["points"][:, :2], g["X0"][:]
                t_out = float(g.attrs["time"])
            drift = np.hypot(x[:, 0], x[:, 1]) - np.hypot(X[:, 0], X[:, 1])
            sc = ax.scatter(x[:, 0], x[:, 1], c=drift, s=4, cmap="coolwarm", vmin=-0.2,
                            vmax=0.2)
            ax.set_aspect("equal")
            ax.set_xlim(-1.5, 1.5)
            ax.set_ylim(-1.5, 1.5)
            ax.set_xticks(np.arange(-1.5, 1.51, 0.125), minor=True)
            ax.set_yticks(np.arange(-1.5, 1.51, 0.125), minor=True)
            ax.grid(which="minor", lw=0.3)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            ax.set_title(f"{shape}, t = {t_out:.3g} s (output {int(key)})\n{note}", fontsize=8)
    fig.colorbar(sc, ax=axes, shrink=0.8, label="radial drift |x| - |X| [m]")
    fig.savefig(os.path.join(a.out, "vortex_A1_h0125.png"), dpi=90)


def cut(a):
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(a.out, exist_ok=True)
    numbers = (3.0, 4.5, 6.0)
    fig, axes = plt.subplots(1, len(numbers), figsize=(4.2 * len(numbers), 2.4),
                             layout="constrained")
    with tempfile.TemporaryDirectory() as tmp:
        for ax, n in zip(axes, numbers, strict=True):
            stem = os.path.join(tmp, f"cut{n}")
            cmd = ["mpiexec", "-n", str(a.ranks), sys.executable, "-m", "petscmpm",
                   "-options_file", "options/vertical_cut.opts", "-mpm_tresca_su",
                   repr(2e4 / n), "-mpm_final_time", "3", "-mpm_monitor", "0",
                   "-mpm_summary", stem + ".json", "-mpm_output", stem,
                   "-mpm_output_fields", "plastic_shear_strain"]
            subprocess.run(cmd, check=True, capture_output=True)
            with open(stem + ".json") as fh:
                e = json.load(fh)["errors"]
            print(f"vertical cut N = {n}: max displacement {e['max_displacement']:.4f} H, "
                  f"crest settlement {e['crest_settlement']:.4f} H")
            with h5py.File(stem + ".h5", "r") as f:
                g = f["particles"][sorted(f["particles"])[-1]]
                x, xi = g["points"][:, :2], np.ravel(g["plastic_shear_strain"][:])
            sc = ax.scatter(x[:, 0], x[:, 1], c=xi, s=3, cmap="viridis", vmin=0.0, vmax=0.5)
            ax.set_aspect("equal")
            ax.set_xlim(0.0, 3.0)
            ax.set_ylim(0.0, 1.1)
            ax.set_title(f"N = {n}: crest settlement {e['crest_settlement']:.3f} H", fontsize=9)
    fig.colorbar(sc, ax=axes, shrink=0.9, label="plastic shear strain")
    fig.savefig(os.path.join(a.out, "vertical_cut.png"), dpi=100)


def _outputs(h5name):
    """Every particle output of a file: list of (time, dict of arrays), in step order."""
    import h5py

    out = []
    with h5py.File(h5name, "r") as f:
        for key in sorted(f["particles"]):
            g = f["particles"][key]
            out.append((float(g.attrs["time"]), {k: g[k][...] for k in g}))
    return out


def slope(a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(a.out, exist_ok=True)
    fields = "v,stress,X0,body"
    with tempfile.TemporaryDirectory() as tmp:
        runs = {}
        for tag, extra in (("staged", []), ("k0", ["-mpm_stages", "scene_slope_k0.opts"])):
            stem = os.path.join(tmp, tag)
            cmd = ["mpiexec", "-n", str(a.ranks), sys.executable, "-m", "petscmpm",
                   "-options_file", "options/scene_slope.opts", *extra, "-mpm_monitor", "0",
                   "-mpm_summary", stem + ".json", "-mpm_output", stem,
                   "-mpm_output_fields", fields, "-mpm_output_interval", "100"]
            subprocess.run(cmd, check=True, capture_output=True)
            with open(stem + ".json") as fh:
                runs[tag] = (json.load(fh), _outputs(stem + ".h5"))
    summary, staged = runs["staged"]
    _, k0 = runs["k0"]
    rho_g_h = 1800 * 9.81 * 5.0
    # the start of stage 2 (t = 1 s): the gravity-loaded state, its toe excavated
    t_grav, grav = next((t, g) for t, g in staged if t >= 1.0 - 1e-9)
    _, k0_raw = k0[0]
    _, k0_eq = k0[-1]

    def s(g, c):
        return g["stress"].reshape(-1, 9)[:, c]

    order = np.argsort(grav["id"])
    by_id = {k: v[order] for k, v in grav.items()}
    def matched(g):  # the rows of g with the ids of by_id (the toe is gone from by_id)
        o = np.argsort(g["id"])
        pos = np.searchsorted(g["id"][o], by_id["id"])
        return {k: v[o][pos] for k, v in g.items()}

    raw, eq = matched(k0_raw), matched(k0_eq)
    clay = by_id["body"] == 1
    for name, g in (("K0 (raw)", raw), ("K0 then equilibrium", eq)):
        dyy = np.abs(s(g, 4) - s(by_id, 4))[clay].mean() / rho_g_h
        dxx = np.abs(s(g, 0) - s(by_id, 0))[clay].mean() / rho_g_h
        print(f"slope: {name} against gravity loading in the clay: mean |d sigma_yy| = "
              f"{dyy:.4f} rho g H, mean |d sigma_xx| = {dxx:.4f} rho g H")
    t_end, last = staged[-1]
    u = np.hypot(*(last["points"][:, :2] - last["X0"][:, :2]).T)
    print(f"slope: stage 2 removed {summary['excavation']['particles']} particles; at t = "
          f"{t_end:g} s the largest displacement is {u.max():.3f} m; stages "
          + ", ".join(f"{k}: {v['steps']} steps {v['wall_s']:.1f} s"
                      for k, v in summary["stages"].items()))
    fig, ax = plt.subplots(2, 2, figsize=(10, 5.6), layout="constrained")
    x0 = staged[0][1]["points"]
    ax[0, 0].scatter(x0[:, 0], x0[:, 1], c=staged[0][1]["body"], s=4, cmap="Set2",
                     vmin=0, vmax=7)
    exc = np.array([(8, 1), (12, 1), (12, 2), (8, 2), (8, 1)])
    ax[0, 0].plot(exc[:, 0], exc[:, 1], "k--", lw=1)
    ax[0, 0].set_title("t = 0: base and clay bodies; dashed: the toe (stage 2)", fontsize=8)
    xg = by_id["points"]
    sc = ax[0, 1].scatter(xg[:, 0], xg[:, 1], c=s(by_id, 4) / 1e3, s=4, cmap="viridis")
    fig.colorbar(sc, ax=ax[0, 1], label="sigma_yy [kPa]")
    ax[0, 1].set_title(f"after stage 1 (implicit gravity loading) and the excavation, "
                       f"t = {t_grav:g} s", fontsize=8)
    sc = ax[1, 0].scatter(xg[clay, 0], xg[clay, 1],
                          c=(s(raw, 0) - s(by_id, 0))[clay] / 1e3, s=4, cmap="coolwarm",
                          vmin=-15, vmax=15)
    fig.colorbar(sc, ax=ax[1, 0], label="sigma_xx: K0 - gravity loading [kPa]")
    ax[1, 0].set_title("K0 against gravity loading: horizontal stress", fontsize=8)
    sc = ax[1, 1].scatter(last["points"][:, 0], last["points"][:, 1], c=u, s=4,
                          cmap="magma_r", vmin=0)
    fig.colorbar(sc, ax=ax[1, 1], label="displacement [m]")
    ax[1, 1].set_title(f"stage 2 (toe excavated, Tresca, explicit), t = {t_end:g} s",
                       fontsize=8)
    for axi in ax.ravel():
        axi.set_aspect("equal")
        axi.set_xlim(0, 16)
        axi.set_ylim(0, 7)
        axi.set_xlabel("x [m]")
        axi.set_ylabel("y [m]")
    fig.savefig(os.path.join(a.out, "scene_slope.png"), dpi=100)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("figure", choices=("time-integration", "nullspace", "vortex", "cut",
                                       "slope"))
    ap.add_argument("--ranks", type=int, default=1)
    ap.add_argument("--out", default="out/img", help="folder of the figures (docs/img to "
                    "refresh the committed ones)")
    a = ap.parse_args(argv)
    {"time-integration": time_integration, "nullspace": nullspace, "vortex": vortex,
     "cut": cut, "slope": slope}[a.figure](a)


if __name__ == "__main__":
    main()
