"""Estimate petscmpm's parallel efficiency at many ranks for a large landslide, from the
per-rank costs measured on this machine (docs/performance.md, "Beyond this machine").

    .venv/bin/python tools/scaling_estimate.py [--particles 1e8] [--ranks 2,64,1024]

The scene is the Sainte-Monique slope of options/sainte_monique.opts (340 m x 30 m, the
clay below the slope profile, air above), refined until it holds about ``--particles``
particles at 2 x 2 per cell.  For each rank count the DMDA partition is the one PETSc
chooses (DMDASetUp's m x n rule, even ownership ranges); every rank's particles are counted
from the filled cells, its ghost exchange from its block's perimeter, and the time of a step
is that of the slowest rank:
    t_rank = c_p N_p + c_n N_nodes + halo bytes / bandwidth + neighbours x latency
             + allreduces x latency x log2(P)
with the measured c_p, c_n and assumed network figures (printed).  Efficiency = the ideal
time (all work / P on perfectly balanced ranks without communication) / the slowest rank's.
Each rank count is estimated twice: PETSc's even ranges, and the ranges petscmpm.balance
cuts from the particles per slab (its layout choice included).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

# the slope: clay below this profile (options/sainte_monique.opts)
PROFILE = [(-100.0, 26.7), (100.0, 26.7), (137.5, 10.0), (240.0, 10.0)]
X0, X1, Y1 = -100.0, 240.0, 30.0
H_REF, N_REF = 0.2, 705_313  # the reference scene's cell size and particle count

# measured on this machine (docs/performance.md): the Sainte-Monique stage-2 step
# (uGIMP, Tresca, node anti-locking, generalized-alpha) 0.19 s for 695,737 particles on 2
# ranks = 546 ns a particle-step a rank; the grid update about 28 ns a node (7 ns a
# particle-step at 4 particles a cell)
C_P = 546e-9
C_N = 28e-9
# assumed network (a typical InfiniBand cluster): bandwidth a rank, latency a message
BANDWIDTH = 5e9
LATENCY = 2e-6
DOF_EXCHANGED = 7 + 6 + 1  # P2G Vec (local-to-global), grid state (global-to-local), anti-locking
GHOST = 2  # uGIMP's stencil width
ALLREDUCES = 4  # per step: dt (max speed), blow-up checks, particle counts


def petsc_layout(M, N, P):
    """DMDASetUp's default m x n for P ranks on an M x N grid (M along x)."""
    m = max(1, int(0.5 + math.sqrt(M * P / N)))
    while m > 0:
        n = P // m
        if m * n == P:
            break
        m -= 1
    if M > N and m < n:
        m, n = n, m
    return m, n


def ranges(M, m):
    """Even ownership ranges of M cells over m ranks (PETSc's: the first M % m get one more)."""
    sizes = np.full(m, M // m) + (np.arange(m) < M % m)
    return np.concatenate([[0], np.cumsum(sizes)])


def filled_cells(h):
    """Boolean (N, M) map of the cells whose centre lies in the clay."""
    M, N = round((X1 - X0) / h), round(Y1 / h)
    xc = X0 + h * (np.arange(M) + 0.5)
    yc = h * (np.arange(N) + 0.5)
    top = np.interp(xc, [p[0] for p in PROFILE], [p[1] for p in PROFILE])
    return yc[:, None] < top[None, :], M, N


def balanced(filled, P, ppc2):
    """The ranges petscmpm.balance cuts for this filled map (prefix sums of the particles
    per slab along each axis, the layout with the smallest largest rank): (m, n, rx, ry)
    as cell boundaries."""
    from petscmpm.balance import split_slabs
    from petscmpm.grid import factorizations

    N, M = filled.shape
    cols, rows = ppc2 * filled.sum(0), ppc2 * filled.sum(1)
    best = None
    for m, n in factorizations(P, 2):
        sx = split_slabs(cols, m, GHOST) if m > 1 else np.array([M + 1])
        sy = split_slabs(rows, n, GHOST) if n > 1 else np.array([N + 1])
        if sx is None or sy is None:
            continue
        rx = np.minimum(np.concatenate([[0], np.cumsum(sx)]), M)
        ry = np.minimum(np.concatenate([[0], np.cumsum(sy)]), N)
        worst = _per_block(filled, rx, ry, ppc2).max()
        if best is None or worst < best[0]:
            best = (worst, m, n, rx, ry)
    return best[1:]


def _per_block(filled, rx, ry, ppc2):
    """Particles per rank block of cell ranges rx (x) and ry (y): prefix sums."""
    N, M = filled.shape
    cs = np.zeros((N + 1, M + 1))
    cs[1:, 1:] = np.cumsum(np.cumsum(filled, 0), 1)
    return ppc2 * (cs[np.ix_(ry[1:], rx[1:])] - cs[np.ix_(ry[:-1], rx[1:])]
                   - cs[np.ix_(ry[1:], rx[:-1])] + cs[np.ix_(ry[:-1], rx[:-1])])


def estimate(h, P, ppc2=4, balance=False):
    filled, M, N = filled_cells(h)
    if balance:
        m, n, rx, ry = balanced(filled, P, ppc2)
    else:
        m, n = petsc_layout(M, N, P)
        rx, ry = ranges(M, m), ranges(N, n)
    per = _per_block(filled, rx, ry, ppc2)  # particles per rank block
    nx, ny = np.diff(rx)[None, :], np.diff(ry)[:, None]
    nodes = (nx + 1) * (ny + 1)
    halo = 2 * GHOST * (nx + ny) + 4 * GHOST * GHOST  # ghost nodes around a block
    neighbours = 8 if P > 1 else 0
    comm = (halo * DOF_EXCHANGED * 8 / BANDWIDTH + 3 * neighbours * LATENCY
            + ALLREDUCES * LATENCY * max(1.0, math.log2(P)))
    comm = comm if P > 1 else np.zeros_like(per)
    t = C_P * per + C_N * nodes + comm
    ideal = (C_P * per.sum() + C_N * (M + 1) * (N + 1)) / P
    slowest = int(np.argmax(t))
    return {"cells": (M, N), "layout": (m, n), "particles": int(per.sum()),
            "max_per_rank": int(per.max()), "mean_per_rank": per.mean(),
            "idle_ranks": int((per == 0).sum()), "t_step": float(t.max()),
            "t_comm": float(comm.flat[slowest]), "efficiency": ideal / float(t.max()),
            "balanced_efficiency": ideal / (ideal + float(comm.max()))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=float, default=1e8)
    ap.add_argument("--ranks", default="2,64,1024")
    a = ap.parse_args(argv)
    h = H_REF * math.sqrt(N_REF / a.particles)
    h = (X1 - X0) / round((X1 - X0) / h)
    print(f"scene: Sainte-Monique slope at h = {h:.4g} m; c_p = {C_P * 1e9:.0f} ns, "
          f"c_n = {C_N * 1e9:.0f} ns, {BANDWIDTH / 1e9:g} GB/s, {LATENCY * 1e6:g} us latency")
    print("| ranks | layout | particles | max / mean per rank | idle ranks | step [s] | "
          "communication [ms] | efficiency | balanced efficiency |")
    print("|---|---|---|---|---|---|---|---|---|")
    for P in (int(r) for r in a.ranks.split(",")):
        for bal in (False, True):  # PETSc's even ranges, then petscmpm.balance's cuts
            e = estimate(h, P, balance=bal)
            print(f"| {P} | {'balanced ' if bal else ''}{e['layout'][0]} x {e['layout'][1]} "
                  f"| {e['particles']:.3g} | {e['max_per_rank'] / e['mean_per_rank']:.2f} | "
                  f"{e['idle_ranks']} | {e['t_step']:.3g} | {1e3 * e['t_comm']:.3f} | "
                  f"{e['efficiency']:.2f} | {e['balanced_efficiency']:.3f} |")


if __name__ == "__main__":
    main()
