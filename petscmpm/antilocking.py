"""Volumetric anti-locking: the particles' volumetric strain rate replaced by a smoothed one.

Seed §2.3.6 (eq. 58-59; Mast et al. 2012).  Low-order interpolation cannot represent an
isochoric velocity field with as many constraints as particles, so nearly incompressible
or plastically isochoric flow (Tresca, undrained clay) locks: too stiff, too strong.  Before
the constitutive update the volumetric part of each particle's velocity gradient,
tr(L_p)/d I, is replaced by

    cell: the mass-weighted mean over the particles of its cell,
          tr_c = sum_{p in c} m_p tr(L_p) / sum_{p in c} m_p                  (eq. 58)
          (one volumetric constraint per cell, like one-point quadrature);
    node: the nodal projection interpolated back,
          tr_p = sum_i S_ip (sum_q S_iq m_q tr(L_q)) / m_i                   (eq. 59).

The deviatoric part is unchanged.  A particle's cell is owned by its rank (migration
keeps them together), so the cell mean needs no communication; the node variant is a
P2G/G2P round trip.  ``-mpm_antilocking``: both variants in the explicit steppers, the cell
variant (B-bar, with its consistent tangent) in the implicit one.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from petsc4py import PETSc

from petscmpm.transfer import no_gradient


@nb.njit(cache=True)
def locate_cells(x, lo, inv_h, cstart, cshape, cell):
    """Owned-cell index of every particle (the cell the step's shape functions were
    evaluated in); returns the first particle outside this rank's cells, or -1."""
    n, dim = x.shape
    bad = -1
    for p in range(n):
        k = 0
        stride = 1
        for d in range(dim):
            c = int(math.floor((x[p, d] - lo[d]) * inv_h)) - cstart[d]
            if c == cshape[d]:
                c -= 1  # on the upper face of the last owned cell
            if (c < 0 or c >= cshape[d]) and bad < 0:
                bad = p
            k += min(max(c, 0), cshape[d] - 1) * stride
            stride *= cshape[d]
        cell[p] = k
    return bad


@nb.njit(cache=True, inline="always")
def _trace(L, p, dim):
    """tr(L_p), with the hoop entry L_tt (column dim^2) of an axisymmetric run."""
    tr = 0.0
    for a in range(dim):
        tr += L[p, a * dim + a]
    if L.shape[1] > dim * dim:
        tr += L[p, dim * dim]
    return tr


@nb.njit(cache=True, inline="always")
def _shift(L, p, dim, shift):
    """L_p += shift I (the hoop entry too when there is one)."""
    for a in range(dim):
        L[p, a * dim + a] += shift
    if L.shape[1] > dim * dim:
        L[p, dim * dim] += shift


@nb.njit(cache=True)
def cell_mean_volumetric(cell, mass, L, work):
    """Replace tr(L_p)/d I by the mass-weighted mean of the particle's cell (eq. 58), in
    place; d counts the hoop direction of an axisymmetric run (L with dim^2 + 1 columns).
    ``work`` (owned cells, 2)."""
    n = cell.shape[0]
    dim = 1 if L.shape[1] == 1 else 2
    nd = dim + (1 if L.shape[1] > dim * dim else 0)
    work[:] = 0.0
    for p in range(n):
        work[cell[p], 0] += mass[p, 0] * _trace(L, p, dim)
        work[cell[p], 1] += mass[p, 0]
    for p in range(n):
        _shift(L, p, dim, (work[cell[p], 0] / work[cell[p], 1] - _trace(L, p, dim)) / nd)


@nb.njit(cache=True)
def trace_rows(L, dim, out):
    """out_p = tr(L_p) (with the hoop entry)."""
    for p in range(L.shape[0]):
        out[p] = _trace(L, p, dim)


@nb.njit(cache=True)
def p2g_mass_weighted(idx, w, mass, s, out):
    """out_i += sum_p w_ip m_p s_p: the numerator of the nodal projection of s."""
    n, nn = w.shape
    for p in range(n):
        for k in range(nn):
            out[idx[p, k]] += w[p, k] * mass[p, 0] * s[p]


@nb.njit(cache=True)
def nodal_quotient(num, g, mtol):
    """num_i <- num_i / m_i (m_i = g[i, 0]), zero on nodes without mass."""
    for i in range(num.shape[0]):
        num[i] = num[i] / g[i, 0] if g[i, 0] > mtol else 0.0


@nb.njit(cache=True)
def set_volumetric(L, tr_new, dim):
    """L_p <- L_p + (tr_new_p - tr(L_p))/d I (d with the hoop direction, as above)."""
    nd = dim + (1 if L.shape[1] > dim * dim else 0)
    for p in range(L.shape[0]):
        _shift(L, p, dim, (tr_new[p, 0] - _trace(L, p, dim)) / nd)


class AntiLocking:
    """The smoothing chosen by ``-mpm_antilocking`` (cell or node)."""

    def __init__(self, kind, grid):
        self.kind = kind
        self.grid = grid
        cs, ce = grid.owned_cells()
        self.cstart, self.cshape = cs, ce - cs
        self.work = np.zeros((int(np.prod(self.cshape)), 2))
        self.cell = np.zeros(0, dtype=np.int64)
        self._tr = np.zeros((0, 2))  # per particle: tr(L_p), its nodal projection
        self._loc = self._glob = None  # nodal sums (one row per node and field)

    def locate(self, sim, x):
        """Record each particle's cell at the positions the step's shape functions use
        (before the G2P moves them).  Collective."""
        if self.kind != "cell":
            return
        g = self.grid
        if self.cell.shape[0] < x.shape[0]:
            self.cell = np.zeros(int(x.shape[0] * 1.25) + 16, dtype=np.int64)
        bad = locate_cells(x, g.lo, 1.0 / g.h, self.cstart, self.cshape,
                           self.cell[:x.shape[0]])
        bad_id = sim.particles.flagged_id(bad)
        if bad_id >= 0:  # migration keeps particles in their rank's cells
            raise RuntimeError(f"anti-locking: particle id {bad_id} is outside its rank's "
                               "cells")

    def apply(self, sim, cache, L):
        """Smooth the volumetric part of L (n, dim*dim) of the local particles.  Collective
        for the node variant."""
        from petscmpm import transfer

        parts, g = sim.particles, self.grid
        if self.kind == "cell":
            with parts.access("mass") as m:
                cell_mean_volumetric(self.cell[:L.shape[0]], m, L, self.work)
            return
        n, dim = L.shape[0], g.dim
        if self._tr.shape[0] < n:
            self._tr = np.zeros((int(n * 1.25) + 16, 2))
        tr, tr_new = self._tr[:n, 0], self._tr[:n, 1:]
        trace_rows(L, dim, tr)
        # tr_i = sum_p w_ip m_p tr(L_p) / m_i with m_i of the step's P2G (the same particles
        # and weights: the assembly's owned array still holds it), ghosted, then
        # interpolated back (seed eq. 59)
        B = sim.field_layout.count
        dm = g.dm_with_dof(B)
        if self._loc is None:
            self._loc, self._glob = dm.createLocalVec(), dm.createGlobalVec()
        self._loc.zeroEntries()
        with parts.access("mass") as m:
            p2g_mass_weighted(cache.idx, cache.w, m, tr, self._loc.getArray())
        self._glob.zeroEntries()
        dm.localToGlobal(self._loc, self._glob, addv=PETSc.InsertMode.ADD_VALUES)
        mass = sim.assembly.glob.getArray(readonly=True).reshape(-1, sim.assembly.dof)
        nodal_quotient(self._glob.getArray(), mass, sim.mass_tol)
        dm.globalToLocal(self._glob, self._loc)
        transfer.interpolate(cache.idx, cache.w,
                             self._loc.getArray(readonly=True).reshape(-1, 1), 0, tr_new)
        set_volumetric(L, tr_new, dim)


# ------------------------------------------------------------------ implicit (B-bar)
# The implicit stepper smooths its trial gradient the same way: H̄_p = H_p + (t̄_c - tr H_p)/d I
# with t̄_c = Σ_{q in c} m_q tr H_q / Σ m_q (eq. 58 on the increment: B-bar, Hughes 1980).
# With T = dP/dH, the consistent tangent of f_ia = Σ_p V_p P_aA(H̄_p) ∂_A w_ip is
#   K_ia,jb = Σ_p V_p ∂_A w_ip [T'_aAbB ∂_B w_jp + (1/d) Σ_c T_aAcc ḡ_jb(c(p))],
#   T'_aAbB = T_aAbB - δ_bB (1/d) Σ_c T_aAcc,     ḡ_jb(c) = Σ_{q in c} (m_q/M_c) ∂_b w_jq:
# the particle's own term with the deviatoric-projected T', plus one outer product per cell
# (non-symmetric: a GMRES-type KSP).


@nb.njit(cache=True)
def project_tangent(T, dim):
    """T <- T': the tangent acting on the deviatoric part of H only, in place."""
    n = T.shape[0]
    for p in range(n):
        for a in range(dim):
            for A in range(dim):
                s = 0.0
                for c in range(dim):
                    s += T[p, ((a * dim + A) * dim + c) * dim + c]
                for b in range(dim):
                    T[p, ((a * dim + A) * dim + b) * dim + b] -= s / dim


@nb.njit(cache=True)
def cell_tangent_triplets(order, starts, idx, gw, vol0, F, T0, mass, dim, rows, cols, vals,
                          q0, count_only):
    """Triplets of the cell term Σ_c G_c ⊗ ḡ_c (see above) from q0 on; T0 the unprojected
    tangent, ``order`` the particles sorted by cell, ``starts`` the cell offsets into it.
    Returns the next free triplet (``count_only``: just that, nothing written)."""
    nn = idx.shape[1]
    cap = 64
    nodes = np.empty(cap, dtype=np.int64)
    G = np.zeros((cap, 2))
    Gb = np.zeros((cap, 2))
    q = q0
    for c in range(starts.shape[0] - 1):
        s0, s1 = starts[c], starts[c + 1]
        if s1 == s0:
            continue
        mc = 0.0
        for k in range(s0, s1):
            mc += mass[order[k], 0]
        nloc = 0
        for k in range(s0, s1):
            p = order[k]
            if dim == 1:
                vol = vol0[p, 0] * F[p, 0]
            else:
                vol = vol0[p, 0] * (F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2])
            om = mass[p, 0] / mc
            for m in range(nn):
                if no_gradient(gw, p, m, dim):  # a padded slot adds nothing (see
                    continue  # steppers.implicit.tangent_triplets)
                node = idx[p, m]
                j = -1
                for t in range(nloc):
                    if nodes[t] == node:
                        j = t
                        break
                if j < 0:
                    if nloc == cap:
                        raise ValueError("anti-locking tangent: more than 64 nodes in a cell")
                    j = nloc
                    nodes[j] = node
                    for a in range(dim):
                        G[j, a] = 0.0
                        Gb[j, a] = 0.0
                    nloc += 1
                for a in range(dim):
                    Gb[j, a] += om * gw[p, m, a]
                    for A in range(dim):
                        tr = 0.0
                        for cc in range(dim):
                            tr += T0[p, ((a * dim + A) * dim + cc) * dim + cc]
                        G[j, a] += vol * gw[p, m, A] * tr / dim
        if count_only:
            q += (nloc * dim) ** 2
            continue
        for i in range(nloc):
            for a in range(dim):
                for j in range(nloc):
                    for b in range(dim):
                        rows[q] = nodes[i] * dim + a
                        cols[q] = nodes[j] * dim + b
                        vals[q] = G[i, a] * Gb[j, b]
                        q += 1
    return q


class ImplicitAntiLocking:
    """The cell variant on the implicit stepper's trial gradient, with its tangent."""

    kind = "cell"

    def __init__(self, grid):
        self.cells = AntiLocking("cell", grid)
        self.order = np.zeros(0, dtype=np.int64)
        self.starts = np.zeros(1, dtype=np.int64)

    def locate(self, sim, x):
        """Cells of the particles at the positions the step's shapes use."""
        self.cells.locate(sim, x)
        cell = self.cells.cell[:x.shape[0]]
        self.order = np.argsort(cell, kind="stable")
        self.starts = np.zeros(self.cells.work.shape[0] + 1, dtype=np.int64)
        np.cumsum(np.bincount(cell, minlength=self.cells.work.shape[0]), out=self.starts[1:])

    def smooth(self, sim, H):
        with sim.particles.access("mass") as m:
            cell_mean_volumetric(self.cells.cell[:H.shape[0]], m, H, self.cells.work)
