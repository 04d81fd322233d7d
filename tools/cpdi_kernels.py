"""The fused CPDI1 P2G and G2P kernels alone (docs/performance.md, "Session 19").

    .venv/bin/python tools/cpdi_kernels.py [--h 0.002] [--repeat 15] [--modules M1,M2]

Builds the benchmark block (options/bench_block.opts, CPDI1, 2 x 2 particles per cell;
h = 0.002 m: 1e6 particles), runs 3 steps, then times ``p2g_cpdi1`` and ``g2p_cpdi1`` of
each module named in ``--modules`` (importable names; default petscmpm.fused_cpdi: put a
copy of an older kernel module on PYTHONPATH to compare) on the same particle and grid
arrays, calls alternating, and prints the fastest of ``--repeat`` calls each (the kernel
call alone) and the
largest difference of every module's results from the first's (the G2P reads a random
grid state).  One process, one core.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from mpmtest import make_sim, read_opts_file  # noqa: E402

from petscmpm import fused  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h", type=float, default=0.002)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--modules", default="petscmpm.fused_cpdi")
    a = ap.parse_args(argv)
    mods = []
    for m in a.modules.split(","):
        try:
            mods.append(importlib.import_module(m))
        except ImportError as err:
            raise SystemExit(f"option --modules: value {m!r} is not allowed; no importable "
                             f"module ({err}): give module names on PYTHONPATH") from None
        if not all(hasattr(mods[-1], k) for k in ("p2g_cpdi1", "g2p_cpdi1")):
            raise SystemExit(f"option --modules: value {m!r} is not allowed; it has no "
                             "p2g_cpdi1 and g2p_cpdi1 kernels")
    if a.h <= 0 or a.repeat < 1:
        raise SystemExit(f"options --h {a.h} / --repeat {a.repeat}: not allowed; a positive "
                         "cell size and at least one call")
    opts = {**read_opts_file("bench_block.opts"), "mpm_h": a.h, "mpm_shape": "cpdi1",
            "mpm_max_steps": 3, "mpm_monitor": 0}
    sim = make_sim(opts)
    sim.run()
    grid, parts, asm = sim.grid, sim.particles, sim.assembly
    param = sim.shape.param(grid, parts)
    names = ["x", "mass", "v", "vol0", "F", "stress"]
    with parts.access(*names) as views:
        f = {k: fused.flat(np.array(v)) for k, v in zip(names, views, strict=True)}
    out = np.zeros(asm.glob.getArray().size)
    gw = 6
    state = np.random.default_rng(0).standard_normal(out.size // asm.dof * gw)
    L = np.zeros(4 * parts.local_size)
    home = tuple(float(c) for c in np.concatenate(parts.home_box(grid)))

    def p2g(m):
        """(seconds of the kernel call, its result)"""
        out[:] = 0.0
        t = time.perf_counter()
        m.p2g_cpdi1(f["x"], grid.lo, grid.h, grid.ncells_array, grid.ghost_start,
                    grid.ghost_size, param, f["mass"], f["v"], None, 0, f["vol0"], f["F"],
                    f["stress"], fused.flat(asm.no_body), asm.gravity, out)
        return time.perf_counter() - t, out.copy()

    def g2p(m):
        x, v = f["x"].copy(), f["v"].copy()
        args = (x, grid.lo, grid.h, grid.ncells_array, grid.ghost_start, grid.ghost_size,
                param, state, gw, 1e-6, 1.0, v, L, None, None, None)
        # kernels before session 19 take no home box
        takes_home = len(inspect.signature(m.g2p_cpdi1.py_func).parameters) > len(args)
        t = time.perf_counter()
        m.g2p_cpdi1(*args, *((home,) if takes_home else ()))
        return time.perf_counter() - t, np.concatenate([x, v, L])

    first = {}
    for m in mods:
        for name, k in (("P2G", p2g), ("G2P", g2p)):
            r = k(m)[1]  # compiles
            if name in first:
                print(f"{m.__name__} {name}: largest difference from {mods[0].__name__} "
                      f"{np.abs(r - first[name]).max():.1e} (of {np.abs(first[name]).max():.3g})")
            else:
                first[name] = r
    best = {}
    for _ in range(a.repeat):
        for m in mods:
            for name, k in (("P2G", p2g), ("G2P", g2p)):
                t = k(m)[0]
                best[m.__name__, name] = min(best.get((m.__name__, name), np.inf), t)
    print(f"{parts.local_size} particles, fastest of {a.repeat} calls:")
    for (m, name), t in best.items():
        print(f"  {m:28s} {name} {t * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
