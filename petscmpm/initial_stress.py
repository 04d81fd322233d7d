"""Geostatic (K0) initial stress from the weight of the material above each particle.

With gravity g along -y (-x in 1D, -z in 3D), each particle's vertical stress is the weight
of its column per unit width (area in 3D; Terzaghi's overburden):

    sigma_v,p = -g ( sum_{q above p in its column} m_q + m_p / 2 ) / s,

the columns being the strips of width s = h / ppc (-mpm_ppc) around the lattice lines
(s^2 the area of a 3D column, s^(dim-1) in general).
On the lattice a particle's mass is rho s^dim, so this is exactly -sum_i rho_i g dz_i of
the material above it: a layered, sloping or overhanging scene gets its own overburden, each
body its own density.  The horizontal and out-of-plane stresses are sigma_h = sigma_zz =
K0 sigma_v (both horizontal stresses in 3D) with the body's -body_NAME_k0 (default
nu / (1 - nu), the elastic value of a
laterally confined layer); the shear stress is zero.  A column that spans several ranks
(the y direction is split) adds the weights of the ranks above it: every rank contributes
its columns' totals and sums those of the ranks above.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm.errors import UserError
from petscmpm.materials.per_body import ParticleRange


@nb.njit(cache=True)
def _column_stress(col, y, m, ncol, above, g, s, out):
    """sigma_v per particle: its own column's weight above it on this rank plus ``above``
    (weight of the ranks above, per column); particles sorted here by (col, -y)."""
    n = col.shape[0]
    order = np.argsort(-y, kind="mergesort")  # top first
    acc = above.copy()
    for k in range(n):
        p = order[k]
        c = col[p]
        out[p] = -g * (acc[c] + 0.5 * m[p]) / s
        acc[c] += m[p]
    return out


def k0_stress(sim, bodies):
    """Install the K0 stress on every particle (collective)."""
    dim, grid, parts = sim.dim, sim.grid, sim.particles
    grav = np.asarray(sim.assembly.gravity, dtype=float)
    if np.any(grav[:-1] != 0.0) or grav[-1] > 0.0:
        raise UserError("option -scene_initial_stress: value 'k0' is not allowed with "
                        f"-mpm_gravity {','.join(f'{v:g}' for v in grav)}; K0 needs gravity "
                        "along -" + "xyz"[dim - 1] + " (0,...,-g)")
    g = -grav[-1]
    s = grid.h / sim.ppc
    # columns: strips of width s along every horizontal direction, numbered x fastest
    nper = [int(round((grid.hi[d] - grid.lo[d]) / s)) for d in range(dim - 1)]
    ncol = int(np.prod(nper))
    with parts.access("x", "mass") as (x, m):
        col = np.zeros(x.shape[0], dtype=np.int64)
        stride = 1
        for d in range(dim - 1):
            col += stride * np.clip(np.floor((x[:, d] - grid.lo[d]) / s).astype(np.int64), 0,
                                    nper[d] - 1)
            stride *= nper[d]
        y = x[:, -1].copy()
        mm = m[:, 0].copy()
    # weight of every rank's part of each column, and where the rank sits in y
    mine = np.bincount(col, weights=mm, minlength=ncol)
    ylow = float(grid.lo[-1] + grid.h * grid.owned_start[-1])
    allw = sim.mpi.allgather((ylow, mine))
    above = np.zeros(ncol)
    for yl, w in allw:
        if yl > ylow:  # ranks higher up (the same x slab or not: their columns differ)
            above += w
    sv = np.empty(x.shape[0])
    _column_stress(col, y, mm, ncol, above, g, s ** (dim - 1) if dim == 3 else s, sv)
    for b in bodies:
        r0, r1 = parts.body_range(b.index)
        sigma = np.zeros((r1 - r0, dim * dim))
        sigma[:, -1] = sv[r0:r1]  # sigma_yy (sigma_xx in 1D, sigma_zz in 3D)
        for d in range(dim - 1):  # the horizontal stresses
            sigma[:, d * (dim + 1)] = b.k0 * sv[r0:r1]
        b.material.set_initial_stress(ParticleRange(parts, r0, r1), sigma, b.k0 * sv[r0:r1])
