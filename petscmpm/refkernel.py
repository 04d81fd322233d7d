"""The same-work C reference kernels (``../shared/refkernel``): build and run them.

``python -m petscmpm.bench`` runs the matching C kernel in the same invocation as each
1-rank petscmpm run and prints the ratio petscmpm / C, the figure of merit on a noisy
shared machine.  The kernels are plain serial C programs of one explicit MPM step
(see their README); they are built with ``gcc -O3 -march=native`` into a cache directory.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

# name -> (petscmpm options it matches, particles for a given ng, extra gcc flags)
KERNELS = {
    "mpm2d_linear": {
        "match": {"shape": "linear", "velocity_update": "flip", "material": "linear_elastic",
                  "dim": 2},
        "particles": lambda ng: 4 * ng * ng,          # the unit box, 2 x 2 per cell
        "flags": [],
    },
    "mpm2d_bspline2_apic": {
        "match": {"shape": "bspline2", "velocity_update": "apic", "material": "neo_hookean",
                  "dim": 2},
        "particles": lambda ng: 2.56 * ng * ng,  # [0.1, 0.9]^2, 2 x 2 per cell
        "flags": ["-fopenmp"],
    },
    "mpm3d_bspline2_apic": {
        "match": {"shape": "bspline2", "velocity_update": "apic", "material": "neo_hookean",
                  "dim": 3},
        "particles": lambda ng: ng ** 3,  # [0.25, 0.75]^3, 2 x 2 x 2 per cell
        "flags": ["-fopenmp"],
    },
}
RATE = re.compile(r"particle_steps_per_s ([0-9.e+-]+)|([0-9.e+-]+) particle-steps/s")
COUNT = re.compile(r"particles (\d+)|np=(\d+)")


def source_dir() -> Path:
    """``PETSCMPM_REFKERNEL`` or ``../shared/refkernel`` next to the repository."""
    env = os.environ.get("PETSCMPM_REFKERNEL")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "refkernel"


def matching(shape, update, material, dim=2):
    """The kernel doing the same work as this petscmpm configuration, or None."""
    want = {"shape": shape, "velocity_update": update, "material": material, "dim": dim}
    for name, k in KERNELS.items():
        if k["match"] == want:
            return name
    return None


def grid_for(name, particles):
    """Cells per side that give the kernel about ``particles`` particles."""
    dim = KERNELS[name]["match"]["dim"]
    return max(2, round((particles / KERNELS[name]["particles"](1)) ** (1.0 / dim)))


def build(name, cache=None) -> Path:
    """Compile kernel ``name`` (once; again when its source is newer)."""
    src = source_dir() / f"{name}.c"
    if not src.exists():
        raise FileNotFoundError(f"{src}: the C reference kernels are not there (set "
                                "PETSCMPM_REFKERNEL to their directory)")
    out_dir = Path(cache or os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) \
        / "petscmpm-refkernel"
    out_dir.mkdir(parents=True, exist_ok=True)
    exe = out_dir / name
    if not exe.exists() or exe.stat().st_mtime < src.stat().st_mtime:
        subprocess.run(["gcc", "-O3", "-march=native", *KERNELS[name]["flags"], "-o", str(exe),
                        str(src), "-lm"], check=True)
    return exe


def run(name, ng, steps) -> tuple[int, float]:
    """(particles, particle-steps per second over the timed steps) of one serial run."""
    return run_concurrent(name, ng, steps, 1)


def binding(ranks) -> list[str]:
    """mpiexec's arguments that pin each of ``ranks`` ranks to a core (MPICH's hydra), when
    there are several and they fit the cores; else none."""
    return ["-bind-to", "core"] if 1 < ranks <= (os.cpu_count() or 1) else []


def run_concurrent(name, ng, steps, copies) -> tuple[int, float]:
    """``copies`` serial runs at once (one per core, as MPI ranks would run): (particles of
    one, the mean of their particle-steps per second).  Two copies of the same-work C
    kernel at half the size each are the hardware's answer to what a perfectly parallel
    2-rank step can keep of the 1-rank rate (shared memory bandwidth and L3)."""
    exe = build(name)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cores = os.cpu_count() or 1
    pin = copies > 1 and copies <= cores  # one core each, as binding() pins the ranks
    procs = [subprocess.Popen([str(exe), str(ng), str(steps)], stdout=subprocess.PIPE,
                              text=True, env=env,
                              preexec_fn=(lambda c=c: os.sched_setaffinity(0, {c})) if pin
                              else None)
             for c in range(copies)]
    outs = [p.communicate()[0] for p in procs]
    rates, count = [], 0
    for p, out in zip(procs, outs, strict=True):
        m, c = RATE.search(out), COUNT.search(out)
        if p.returncode or m is None or c is None:
            raise RuntimeError(f"{name}: no particle count or rate in its output: {out!r}")
        count = int(next(g for g in c.groups() if g))
        rates.append(float(next(g for g in m.groups() if g)))
    return count, sum(rates) / len(rates)
