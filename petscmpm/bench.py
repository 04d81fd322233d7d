"""Throughput benchmark of the explicit step (not a test).

    python -m petscmpm.bench --particles 1e5,1e6 --shapes linear,ugimp --ranks 1,2
    python -m petscmpm.bench --filter --particles 1e6 --shapes linear,ugimp,ddmp --ranks 1
    python -m petscmpm.bench --particles 1e6 --shapes cpdi1 --ranks 1,2 --set mpm_projection=imls
    python -m petscmpm.bench --contact --particles 1e6 --ranks 1

Runs options/bench_block.opts (2D elastic block, 4 particles per cell, linear elastic;
``--dim 3``: options/bench_block_3d.opts, the 3D block at 8 particles per cell) for
``--steps`` steps at each size/shape/rank count, and prints a Markdown table of
particle-steps per second per core, parallel efficiency and the share of each PETSc log
phase (Shape, P2G, Grid update, G2P, Material, Migration; the same phases are PETSc log
stages for -log_view) in the time-stepping loop, first step (JIT/cache load) excluded.
Where a same-work C kernel exists (petscmpm.refkernel: linear USL FLIP linear elastic;
quadratic B-spline APIC neo-Hookean with ``--set mpm_velocity_update=apic --set
mpm_material=neo_hookean``) it runs before and after each petscmpm run at the same particle
count and the table gives petscmpm's per-core rate over the C kernel's faster run, and
for R > 1 ranks the C kernel's own efficiency: R copies at once with N/R particles each
(their mean rate over the 1-copy rate at N: the ceiling the shared memory system puts on
a perfectly parallel step).  ``--best-of N`` runs every rank count N times, alternating,
and keeps the fastest of each (efficiencies on a noisy shared machine).  Runs of several
ranks that fit the cores pin each rank to a core (``mpiexec -bind-to core``), and the C
copies alike: unpinned, the two ranks' per-rank G2P times differed by up to 35 % on this
2-core machine (docs/performance.md, "Session 19").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from petscmpm import refkernel

STAGES = ("Shape", "P2G", "Grid update", "G2P", "Material", "Migration")


SCHEME_VARIANTS = {
    "USL FLIP": [], "USL PIC": ["-mpm_velocity_update", "pic"],
    "USL blend": ["-mpm_velocity_update", "blend"],
    "USL APIC": ["-mpm_velocity_update", "apic"],
    "USL XPIC(2)": ["-mpm_velocity_update", "xpic"],
    "USL XPIC(5)": ["-mpm_velocity_update", "xpic", "-mpm_xpic_order", "5"],
    "USF FLIP": ["-mpm_scheme", "usf"], "MUSL FLIP": ["-mpm_scheme", "musl"],
    "USL FLIP, gradient projection": ["-mpm_projection", "gradient"],
    "USL FLIP, IMLS projection (quadratic)": ["-mpm_projection", "imls"],
    "USL FLIP, IMLS projection (linear)": ["-mpm_projection", "imls", "-mpm_imls_order", "1"],
    "generalized-alpha": ["-mpm_stepper", "genalpha"],
}


def block_h(npart, dim=2):
    """Cell size of the unit benchmark block that holds about ``npart`` particles at 2^dim
    per cell."""
    return 1.0 / max(2, round((npart / 2**dim) ** (1.0 / dim)))


BLOCK_OPTS = {2: "options/bench_block.opts", 3: "options/bench_block_3d.opts"}


def run(h, shape, ranks, steps, opts="options/bench_block.opts", extra=()):
    with tempfile.TemporaryDirectory() as tmp:
        summ = os.path.join(tmp, "s.json")
        cmd = ["mpiexec", *refkernel.binding(ranks), "-n", str(ranks), sys.executable, "-m",
               "petscmpm", "-options_file",
               opts, "-mpm_h", repr(h), "-mpm_shape", shape, "-mpm_max_steps", str(steps),
               "-mpm_summary", summ, *extra]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode:
            raise SystemExit(p.stdout + p.stderr)
        with open(summ) as fh:
            return json.load(fh)


def main(argv=None):
    ap = argparse.ArgumentParser(description="explicit-step throughput benchmark")
    ap.add_argument("--particles", default="1e5,1e6")
    ap.add_argument("--shapes", default="linear,ugimp")
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--dim", type=int, default=2, choices=(2, 3),
                    help="main table: the 2D block (options/bench_block.opts) or the 3D one "
                    "(options/bench_block_3d.opts, 8 particles per cell)")
    ap.add_argument("--set", action="append", default=[],
                    help="extra option for every run of the main table, as -name=value "
                    "(repeatable), e.g. mpm_projection=imls")
    ap.add_argument("--column", default="",
                    help="instead: implicit vs damped explicit column at these h (comma list)")
    ap.add_argument("--schemes", action="store_true",
                    help="instead: cost of every time-integration variant relative to USL FLIP")
    ap.add_argument("--filter", action="store_true",
                    help="instead: null-space filter overhead in 1D (wave_1d) and 2D (block)")
    ap.add_argument("--scenes", action="store_true",
                    help="instead: a two-body scene against the same scene as one body")
    ap.add_argument("--contact", action="store_true",
                    help="instead: the two-body scene with one velocity field per body "
                         "(-contact_fields body) against one field for both")
    ap.add_argument("--no-reference", action="store_true",
                    help="do not build and run the same-work C kernels (petscmpm.refkernel)")
    ap.add_argument("--frames", default="",
                    help="instead: implicit updated vs total frame on the large-strain "
                         "column at these h (comma list)")
    ap.add_argument("--compare", default="",
                    help="instead: before/after table: runs without and with this option "
                         "(name=value) alternate --repeat times with the C kernel, the "
                         "fastest of each kept")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--best-of", type=int, default=1,
                    help="main table: run every rank count this many times, alternating, "
                         "and keep the fastest (the efficiency on a noisy machine)")
    ap.add_argument("--memory", action="store_true",
                    help="instead: bytes per particle of the main configurations (fields, "
                         "and the peak resident memory's growth between two sizes)")
    a = ap.parse_args(argv)
    if a.compare and "=" not in a.compare:
        ap.error(f"--compare: value {a.compare!r} is not allowed; give an option as "
                 "name=value (e.g. mpm_fused_kernels=false)")
    if a.compare:
        return compare(a)
    if a.memory:
        return memory(a)
    if a.scenes:
        return scenes(a)
    if a.contact:
        return contact(a)
    if a.frames:
        return frames(a)
    if a.schemes:
        return schemes(a)
    if a.filter:
        return filter_overhead(a)
    if a.column:
        return column(a)
    extra = _set_options(a.set)
    given = dict(zip(extra[::2], extra[1::2], strict=True))
    print("| shape | particles | ranks | particle-steps/s | per core | efficiency | "
          + " | ".join(STAGES) + " | other | C kernel | per core / C | C efficiency |")
    print("|---|---|---|---|---|---|" + "---|" * (len(STAGES) + 4))
    for shape in a.shapes.split(","):
        kernel = None if a.no_reference else refkernel.matching(
            shape, given.get("-mpm_velocity_update", "flip"),
            given.get("-mpm_material", "linear_elastic"), a.dim)
        for npart in (float(s) for s in a.particles.split(",")):
            rank_list = [int(r) for r in a.ranks.split(",")]
            best, c_rate, c_eff, c_count = {}, 0.0, {}, 0
            for _ in range(a.best_of):  # the rank counts alternate; the fastest run counts
                for ranks in rank_list:
                    # the C kernel before and after the petscmpm run; its faster run counts
                    # (the ratio is then a lower bound on this noisy machine)
                    if kernel:
                        c_count, r = refkernel.run(kernel, refkernel.grid_for(kernel, npart),
                                                   a.steps)
                        c_rate = max(c_rate, r)
                    s = run(block_h(npart, a.dim), shape, ranks, a.steps,
                            opts=BLOCK_OPTS[a.dim], extra=extra)
                    if ranks not in best or s["particle_steps_per_s"] > \
                            best[ranks]["particle_steps_per_s"]:
                        best[ranks] = s
                    if kernel:
                        c_rate = max(c_rate, refkernel.run(
                            kernel, refkernel.grid_for(kernel, npart), a.steps)[1])
                        c_eff[ranks] = max(c_eff.get(ranks, 0.0),
                                           _c_share(kernel, npart, ranks, a.steps))
            base = best[rank_list[0]]["particle_steps_per_s"] / rank_list[0]
            for ranks in rank_list:
                s = best[ranks]
                rate = s["particle_steps_per_s"]
                per_core = rate / ranks
                st = s["phase_time_s"]
                loop = s["loop_time_s"]
                shares = " | ".join(f"{100 * st.get(k, 0.0) / loop:.0f} %" for k in STAGES)
                other = 1 - sum(st.get(k, 0.0) for k in STAGES) / loop
                shares += f" | {100 * other:.0f} %"
                ref = (f"{c_rate:.3g} ({c_count:.3g} particles) | {per_core / c_rate:.2f} | "
                       f"{c_eff[ranks] / c_rate:.2f}") if c_rate else "— | — | —"
                print(f"| {shape} | {s['particles']:.3g} | {ranks} | {rate:.3g} | "
                      f"{per_core:.3g} | {per_core / base:.2f} | {shares} | {ref} |",
                      flush=True)


def _c_share(kernel, npart, ranks, steps):
    """The C kernel's rate with one copy per rank running at once, each with the rank's
    share of the particles (their mean; the 1-copy rate for one rank): over the 1-copy
    rate, the hardware's ceiling for a perfectly parallel step."""
    ng = refkernel.grid_for(kernel, npart / ranks)
    return refkernel.run_concurrent(kernel, ng, steps, ranks)[1]


def _set_options(items):
    extra = []
    for item in items:
        k, _, v = item.partition("=")
        extra += [k if k.startswith("-") else "-" + k, v]
    return extra


def compare(a):
    """Before (``--compare`` option left at its default) and after (set) on 1 rank (the
    block of ``--dim``), each
    configuration's runs alternating with the other's and with the same-work C kernel's
    ``--repeat`` times; the fastest run of each is kept (the machine is shared and noisy:
    the ratio to C is the figure that carries over)."""
    extra = _set_options(a.set)
    given = dict(zip(extra[::2], extra[1::2], strict=True))
    after = _set_options([a.compare])
    phases = ("Shape", "P2G", "G2P", "Material", "Grid update", "Migration")
    print(f"| shape | particles | {a.compare} | particle-steps/s | "
          + " | ".join(f"{p} [ns]" for p in phases) + " | C kernel | / C |")
    print("|---|---|---|---|" + "---|" * len(phases) + "---|---|")
    for shape in a.shapes.split(","):
        kernel = None if a.no_reference else refkernel.matching(
            shape, given.get("-mpm_velocity_update", "flip"),
            given.get("-mpm_material", "linear_elastic"), a.dim)
        for npart in (float(s) for s in a.particles.split(",")):
            best = {}
            c_best = 0.0
            for _ in range(a.repeat):
                for label, opts in (("default", []), ("set", after)):
                    s = run(block_h(npart, a.dim), shape, 1, a.steps, opts=BLOCK_OPTS[a.dim],
                            extra=[*extra, *opts])
                    if label not in best or s["particle_steps_per_s"] > \
                            best[label]["particle_steps_per_s"]:
                        best[label] = s
                if kernel:
                    c_best = max(c_best, refkernel.run(
                        kernel, refkernel.grid_for(kernel, npart), a.steps)[1])
            for label, s in best.items():
                per = 1e9 / (s["particles"] * max(1, s["steps"] - 1))  # ns per particle-step
                ph = " | ".join(f"{per * s['phase_time_s'].get(p, 0.0):.0f}" for p in phases)
                rate = s["particle_steps_per_s"]
                ref = f"{c_best:.3g} | {rate / c_best:.2f}" if c_best else "— | —"
                value = "default" if label == "default" else a.compare.partition("=")[2]
                print(f"| {shape} | {s['particles']:.3g} | {value} | {rate:.3g} | {ph} | "
                      f"{ref} |", flush=True)


MEMORY_CONFIGS = {
    "linear elastic, linear": ("linear", []),
    "linear elastic, linear, APIC": ("linear", ["-mpm_velocity_update", "apic"]),
    "neo-Hookean, B-spline 2, APIC": ("bspline2", ["-mpm_velocity_update", "apic",
                                                   "-mpm_material", "neo_hookean"]),
    "Tresca, uGIMP, node anti-locking, generalized-alpha": (
        "ugimp", ["-mpm_material", "tresca", "-mpm_tresca_su", "1e5", "-mpm_antilocking",
                  "node", "-mpm_stepper", "genalpha"]),
    "Mohr-Coulomb, uGIMP": ("ugimp", ["-mpm_material", "mohr_coulomb"]),
    "linear elastic, CPDI2": ("cpdi2", []),
}


def memory(a):
    """Bytes per particle on 1 rank: the registered fields (exact), and the growth of the
    resident memory at the end of the run (the stepping's) and of its peak (the set-up's
    seeding temporaries) from the smaller to the larger ``--particles`` size divided by the
    particles added (fields, shape cache, scratch and the grid's share at 4 particles a
    cell)."""
    sizes = sorted(float(s) for s in a.particles.split(","))
    lo, hi = (sizes[0], sizes[-1]) if len(sizes) > 1 else (sizes[0] / 4, sizes[0])
    print(f"| configuration | field bytes per particle | resident bytes per particle "
          f"while stepping ({lo:.0e} → {hi:.0e}) | the same at the peak (set-up) | "
          f"RSS / peak at {hi:.0e} [MiB] | largest fields |")
    print("|---|---|---|---|---|---|")
    for name, (shape, extra) in MEMORY_CONFIGS.items():
        runs = [run(block_h(n), shape, 1, 3, extra=extra) for n in (lo, hi)]
        fields = runs[1]["particle_field_bytes"]
        top = ", ".join(f"{k} {v}" for k, v in sorted(fields.items(), key=lambda kv: -kv[1])[:4])
        added = runs[1]["particles"] - runs[0]["particles"]
        grow, peak = ((runs[1][k] - runs[0][k]) * 2**20 / added
                      for k in ("rss_mib_per_rank", "peak_rss_mib_per_rank"))
        print(f"| {name} | {sum(fields.values())} | {grow:.0f} | {peak:.0f} | "
              f"{runs[1]['rss_mib_per_rank']:.0f} / {runs[1]['peak_rss_mib_per_rank']:.0f} | "
              f"{top} |", flush=True)


def column(a):
    """Quasi-static column: implicit (4 load steps) vs damped explicit to t = 3 s."""
    ranks = int(a.ranks.split(",")[0])
    print(f"| h [m] | particles | stepper | steps | Newton / Krylov its | error | "
          f"wall time [s] ({ranks} ranks) |")
    print("|---|---|---|---|---|---|---|")
    for h in (float(v) for v in a.column.split(",")):
        for name, opts in (("implicit", "options/column_self_weight.opts"),
                           ("explicit + damping", "options/column_self_weight_explicit.opts")):
            s = run(h, "ugimp", ranks, 10**9, opts=opts)
            ti = s["time_integration"]
            its = (f"{ti['newton_iterations']} / {ti['krylov_iterations']}"
                   if "newton_iterations" in ti else "-")
            print(f"| {h:g} | {s['particles']} | {name} | {s['steps']} | {its} | "
                  f"{s['errors']['stress_normalised']:.4g} | {s['wall_time_s']:.3g} |",
                  flush=True)


def filter_overhead(a):
    """Null-space filter time (its phase timer, the stress recomputation included) as a
    share of the filtered step and as an overhead on the rest of the step, applied every
    step and every 10th; phase ratios within one run are immune to the run-to-run noise of
    comparing two wall times."""
    npart = float(a.particles.split(",")[0])
    ranks = int(a.ranks.split(",")[0])
    print(f"| dim | shape | particles | plain step [ms] | filter [ms] | share of the filtered "
          f"step | overhead every step | overhead every 10th step | ({ranks} ranks, "
          f"{a.steps} steps) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for dim in (1, 2):
        for shape in a.shapes.split(","):
            if dim == 1:  # wave_1d: 2 points per cell on 0..2 m, CFL time step
                h, opts, extra = 4.0 / npart, "options/wave_1d.opts", ["-mpm_dt", "0"]
            else:
                h, opts, extra = block_h(npart), "options/bench_block.opts", []
            plain = run(h, shape, ranks, a.steps, opts=opts, extra=[*extra, "-mpm_filter", "none"])
            ms = 1e3 * plain["loop_time_s"] / max(1, plain["steps"] - 1)
            share = []
            for every in (1, 10):
                s = run(h, shape, ranks, a.steps, opts=opts,
                        extra=[*extra, "-mpm_filter", "nullspace", "-mpm_filter_interval",
                               str(every)])
                filt = s["phase_time_s"]["Filter"]
                share.append(filt / (s["loop_time_s"] - filt))
                if every == 1:
                    fms = 1e3 * filt / max(1, s["steps"] - 1)
            print(f"| {dim} | {shape} | {s['particles']:.3g} | {ms:.1f} | {fms:.1f} | "
                  f"{100 * share[0] / (1 + share[0]):.0f} % | {100 * share[0]:.0f} % | "
                  f"{100 * share[1]:.0f} % |", flush=True)


def scenes(a):
    """Set-up (seeding, K0) and step cost of options/bench_scene.opts (two bodies, two
    materials) against options/bench_scene_one.opts (the same block as one body); the pair
    alternates three times and the fastest step of each is kept (the machine is shared)."""
    npart = float(a.particles.split(",")[0])
    ranks = int(a.ranks.split(",")[0])
    shape = a.shapes.split(",")[0]
    rows = {}
    for _ in range(3):
        for name, opts in (("one body", "options/bench_scene_one.opts"),
                           ("two bodies", "options/bench_scene.opts")):
            s = run(block_h(npart), shape, ranks, a.steps, opts=opts)
            per = 1e3 / max(1, s["steps"] - 1)
            ms = per * s["loop_time_s"]
            best = rows.get(name)
            if best is None or ms < best[1]:
                rows[name] = (s["particles"], ms, per * s["phase_time_s"]["Material"],
                              per * s["phase_time_s"]["Migration"], s["setup_time_s"])
    print(f"| scene ({shape}, {ranks} ranks, {a.steps} steps) | particles | set-up [s] | "
          "step [ms] | material [ms] | migration [ms] | step / one body |")
    print("|---|---|---|---|---|---|---|")
    base = rows["one body"][1]
    for name, (n, ms, mat, mig, setup) in rows.items():
        print(f"| {name} | {n:.3g} | {setup:.2f} | {ms:.1f} | {mat:.1f} | {mig:.1f} | "
              f"{ms / base:.3f} |", flush=True)


def contact(a):
    """Step cost of options/bench_scene.opts (two blocks sliding past each other along a
    full-width interface: every interface node is a contact node) with one velocity field
    per body and friction 0.3 against the same scene with one field; the pair alternates
    three times and the fastest step of each is kept (the machine is shared)."""
    npart = float(a.particles.split(",")[0])
    ranks = int(a.ranks.split(",")[0])
    shape = a.shapes.split(",")[0]
    rows = {}
    for _ in range(3):
        for name, extra in (("one field", ("-contact_fields", "single")),
                            ("field per body", ("-contact_fields", "body",
                                                "-contact_friction", "0.3"))):
            s = run(block_h(npart), shape, ranks, a.steps, opts="options/bench_scene.opts",
                    extra=extra)
            per = 1e3 / max(1, s["steps"] - 1)
            ms = per * s["loop_time_s"]
            if name not in rows or ms < rows[name][1]:
                rows[name] = (s["particles"], ms, {k: per * v for k, v in
                                                   s["phase_time_s"].items()})
    phases = ("Shape", "P2G", "Grid update", "G2P", "Material")
    print(f"| contact ({shape}, {ranks} ranks, {a.steps} steps) | particles | step [ms] | "
          + " | ".join(f"{p} [ms]" for p in phases) + " | step / one field |")
    print("|---|---|---|" + "---|" * len(phases) + "---|")
    base = rows["one field"][1]
    for name, (n, ms, ph) in rows.items():
        print(f"| {name} | {n:.3g} | {ms:.1f} | "
              + " | ".join(f"{ph.get(p, 0.0):.1f}" for p in phases)
              + f" | {ms / base:.3f} |", flush=True)


def frames(a):
    """Cost of the total-Lagrangian frame against the updated one per Newton iteration and
    per load step (options/column_large_strain.opts, CPDI1, 4 load steps), and of the
    stress recovery (the case's error evaluation, one P2G + G2P per stress pair)."""
    ranks = int(a.ranks.split(",")[0])
    print(f"| h [m] | particles | frame | Newton its | loop [s] | per Newton it [ms] | "
          f"per load step [ms] | recovery + errors [ms] | ({ranks} ranks) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for h in (float(v) for v in a.frames.split(",")):
        for frame in ("updated", "total"):
            best = None
            for _ in range(3):
                s = run(h, "cpdi1", ranks, 10**9, opts="options/column_large_strain.opts",
                        extra=["-mpm_implicit_frame", frame])
                if best is None or s["wall_time_s"] < best["wall_time_s"]:
                    best = s
            its = best["time_integration"]["newton_iterations"]
            loop = best["wall_time_s"]
            print(f"| {h:g} | {best['particles']} | {frame} | {its} | {loop:.3f} | "
                  f"{1e3 * loop / its:.2f} | {1e3 * loop / best['steps']:.1f} | "
                  f"{1e3 * best['errors_time_s']:.1f} |", flush=True)


def schemes(a):
    """Particle-steps/s of each variant at the first --particles size, first --ranks."""
    npart = float(a.particles.split(",")[0])
    ranks = int(a.ranks.split(",")[0])
    print(f"| variant ({a.shapes.split(',')[0]}, {npart:.0e} particles, {ranks} ranks) | "
          "particle-steps/s | relative to USL FLIP |")
    print("|---|---|---|")
    base = None
    for name, extra in SCHEME_VARIANTS.items():
        s = run(block_h(npart), a.shapes.split(",")[0], ranks, a.steps, extra=extra)
        rate = s["particle_steps_per_s"]
        base = base or rate
        print(f"| {name} | {rate:.3g} | {rate / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
