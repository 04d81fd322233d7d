"""DDMP: dual-domain MPM gradients (Zhang, Ma & Giguere 2011; seed eq. 35-38).

Weights are the linear hats S_i.  The gradient blends the particle-local one with the
node-based gradient
    grad S_i(x) = alpha(x) grad S_i(x) + (1 - alpha(x)) grad S^bar_i(x)              (eq. 35)
    grad S^bar_i(x) = sum_j S_j(x) (1/V_j) int S_j grad S_i dv,  V_j = int S_j dv    (eq. 36)
which is continuous across cells.  The integrals run over the cells that hold material,
exactly (``cell_integrals``: per cell and axis int N_a N_b = h/3 or h/6 and
int N_a N_b' = +-1/2), gathered on the nodes and summed over the ranks.  Where the material
fills the grid this is the exact grid integral (session 2's closed form, to round-off);
where a free surface cuts cells, the node-based gradient reaches only nodes of occupied
cells, which carry mass -- the grid integrals put up to 24 % of a rim particle's gradient
on massless nodes, and particle-quadrature integrals (Zhang et al.'s) were tried and blow
up next to fixed walls at large deformation (their quadrature of int S_j S_j' is noisy).
The blend alpha(x) must vanish on cell faces for continuity; the seed's eq. 38 is garbled,
and this code uses alpha = prod_d 4 xi_d (1 - xi_d) (1 at the cell centre, 0 on the faces),
a choice, not the seed's formula.  Partition of unity, the zero gradient sum and linear
reproduction (sum_i x_i (x) grad S_i = I) hold for both parts, so for any alpha.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from petsc4py import PETSc


@nb.njit(cache=True, inline="always")
def _axis(xd, lo, inv_h, ncell):
    """(cell index, local coordinate) along one axis; scalars only (an array argument costs
    a reference-count update per call, more than this arithmetic)."""
    s = (xd - lo) * inv_h
    c = int(np.floor(s))
    if c < 0:
        c = 0
    elif c > ncell - 1:
        c = ncell - 1
    return c, s - c


@nb.njit(cache=True)
def cell_integrals(x, lo, h, ncell, cstart, cshape, gstart, gsize, G):
    """Exact dual-domain integrals over the cells that hold material (the owned cells with
    at least one of the points x): G[j, 0] += int_c S_j and G[j, 1 + s dim + d] +=
    int_c S_j d_d S_i for the cell's node pairs, offset slot s = sum_d (i_d - j_d + 1) 3^d.
    Per cell and axis, int N_a N_b = h/3 (a = b) or h/6, int N_a N_b' = +-1/2 (b = 1 / 0)."""
    n, dim = x.shape
    ncl = cshape[0] * (cshape[1] if dim == 2 else 1)
    occupied = np.zeros(ncl, dtype=np.bool_)
    for q in range(n):
        k = 0
        stride = 1
        ok = True
        for d in range(dim):
            c = int(np.floor((x[q, d] - lo[d]) / h))
            if c > ncell[d] - 1:
                c = ncell[d] - 1
            c -= cstart[d]
            if c < 0 or c >= cshape[d]:
                ok = False
            k += c * stride
            stride *= cshape[d]
        if ok:
            occupied[k] = True
    nn = 2 ** dim
    for k in range(ncl):
        if not occupied[k]:
            continue
        c0 = k % cshape[0] + cstart[0]
        c1 = (k // cshape[0] + cstart[1]) if dim == 2 else 0
        for jn in range(nn):
            ja, jb = jn % 2, jn // 2
            j = c0 + ja - gstart[0]
            if dim == 2:
                j += (c1 + jb - gstart[1]) * gsize[0]
            G[j, 0] += (0.5 * h) ** dim
            for i_n in range(nn):
                ia, ib = i_n % 2, i_n // 2
                da = 0.5 if ia == 1 else -0.5
                if dim == 1:
                    G[j, 1 + (ia - ja + 1)] += da
                    continue
                db = 0.5 if ib == 1 else -0.5
                ma = h / 3.0 if ia == ja else h / 6.0
                mb = h / 3.0 if ib == jb else h / 6.0
                s = (ia - ja + 1) + 3 * (ib - jb + 1)
                G[j, 1 + 2 * s] += da * mb
                G[j, 2 + 2 * s] += ma * db


@nb.njit(cache=True)
def ddmp_evaluate(x, lo, h, ncell, gstart, gsize, G, idx, w, gw):
    """Weights: the cell's hats; gradients alpha grad S_i + (1 - alpha) grad S^bar_i with
    grad S^bar_i(x) = sum_j S_j(x) G_ji / G_j0 (eq. 35-36), on the 4^dim nodes base - 1 ..
    base + 2 (x fastest)."""
    n, dim = x.shape
    c = np.zeros(2, dtype=np.int64)
    N = np.empty(4)
    dN = np.zeros((4, 2))
    nn = 2 ** dim
    nk = 4 ** dim
    inv_h = 1.0 / h
    for p in range(n):
        c[0], xi0 = _axis(x[p, 0], lo[0], inv_h, ncell[0])
        xi1 = 0.0
        if dim == 2:
            c[1], xi1 = _axis(x[p, 1], lo[1], inv_h, ncell[1])
        for jn in range(nn):  # the cell's hats, node (a, b) at a + 2 b
            a, b = jn % 2, jn // 2
            na = xi0 if a == 1 else 1.0 - xi0
            da = inv_h if a == 1 else -inv_h
            if dim == 1:
                N[jn], dN[jn, 0] = na, da
            else:
                nb_ = xi1 if b == 1 else 1.0 - xi1
                db = inv_h if b == 1 else -inv_h
                N[jn], dN[jn, 0], dN[jn, 1] = na * nb_, da * nb_, na * db
        alpha = 4.0 * xi0 * (1.0 - xi0)
        if dim == 2:
            alpha *= 4.0 * xi1 * (1.0 - xi1)
        for k in range(nk):
            ka, kb = k % 4, k // 4
            i0, i1 = c[0] - 1 + ka, (c[1] - 1 + kb) if dim == 2 else 0
            inside = 0 <= i0 <= ncell[0] and (dim == 1 or 0 <= i1 <= ncell[1])
            idx[p, k] = ((i0 - gstart[0]) + ((i1 - gstart[1]) * gsize[0] if dim == 2 else 0)
                         if inside else 0)
            w[p, k] = 0.0
            for d in range(dim):
                gw[p, k, d] = 0.0
        for jn in range(nn):
            ja, jb = jn % 2, (jn // 2 if dim == 2 else 0)
            kj = (1 + ja) + (4 * (1 + jb) if dim == 2 else 0)
            w[p, kj] = N[jn]
            for d in range(dim):
                gw[p, kj, d] += alpha * dN[jn, d]
            j = c[0] + ja - gstart[0]
            if dim == 2:
                j += (c[1] + jb - gstart[1]) * gsize[0]
            if G[j, 0] <= 0.0 or N[jn] == 0.0:
                continue
            f = (1.0 - alpha) * N[jn] / G[j, 0]
            for s in range(3 ** dim):
                oa, ob = s % 3 - 1, (s // 3 - 1 if dim == 2 else 0)
                k = (1 + ja + oa) + (4 * (1 + jb + ob) if dim == 2 else 0)
                for d in range(dim):
                    gw[p, k, d] += f * G[j, 1 + s * dim + d]


class DDMPShape:
    name = "ddmp"
    stencil_width = 2  # the node-based gradient reaches one node beyond the cell

    def __init__(self, reader, dim, ppc):
        self.dim = dim
        self.ppc = ppc
        self._loc = self._glob = None

    def fields(self):
        return []

    def nodes_per_particle(self) -> int:
        return 4 ** self.dim

    def _integrals(self, grid, x, particles, ncell):
        """The dual-domain integrals G on the local ghosted nodes, summed over the ranks."""
        if particles is None:
            raise ValueError("ddmp: the node-based gradient integrates over the cells the "
                             "particles occupy; evaluate() needs them")
        dof = 1 + 3**self.dim * self.dim
        dm = grid.dm_with_dof(dof)
        if self._loc is None:
            self._loc, self._glob = dm.createLocalVec(), dm.createGlobalVec()
        self._loc.zeroEntries()
        G = self._loc.getArray().reshape(-1, dof)
        cs, ce = grid.owned_cells()

        def add_cells_of(points):
            cell_integrals(points, grid.lo, grid.h, ncell, cs, ce - cs, grid.ghost_start,
                           grid.ghost_size, G)

        if x.shape[0] == particles.local_size:  # x are the particles (every step)
            add_cells_of(x)
        else:  # other points (tests): the cells the particles occupy
            with particles.access("x") as xp:
                add_cells_of(xp)
        self._glob.zeroEntries()
        dm.localToGlobal(self._loc, self._glob, addv=PETSc.InsertMode.ADD_VALUES)
        dm.globalToLocal(self._glob, self._loc)
        return self._loc.getArray(readonly=True).reshape(-1, dof)

    def evaluate(self, grid, x, cache, particles=None):
        ncell = np.asarray(grid.ncells, dtype=np.int64)
        G = self._integrals(grid, x, particles, ncell)
        ddmp_evaluate(x, grid.lo, grid.h, ncell, grid.ghost_start, grid.ghost_size, G,
                      cache.idx, cache.w, cache.gw)
