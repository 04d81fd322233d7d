"""Null-space filter by local QR on each cell (seed §4.2.2, eq. 102-112; Gritton et al. 2017).

The internal force is f = G (sigma V) (eq. 103-104): G maps the particles' stress-volume
products to the nodes, and its transpose gives the particle velocity gradients,
L = G^T v (eq. 105).  Particle values in null(G) exert no force: the grid cannot see
them, so nothing on the grid ever corrects them (the ringing of eq. 106-108).

What is projected.  For every cell, the local mapping G_c couples the particles inside the
cell to nodes: with ``-mpm_filter_mapping cell`` (default) to the cell's own 2^dim nodes
through the multilinear hat gradients (the MPM mapping, zeta = 1 in eq. 112, whatever shape
the run uses); with ``shape`` to every node they touch through the run's own shape
gradients (then sum_c G_c = G and the filter keeps the nodal forces exactly; for linear
hats both are the same).  A particle tensor field T whose row a,
y_(p,b) = T_p[a, b], has the same layout as a gradient, so it splits into a part in the
column space of G_c^T and a part in null(G_c); the filter keeps the first (eq. 109-111):
    y* = Q_r Q_r^T y,     W^1/2 G_c^T = Q R  (Householder QR with column pivoting),
with W = diag(V_p) so that the projection is orthogonal in the volume inner product and the
removed part is exactly the one that exerts no force.  r is the numerical rank (pivots
below ``tol`` times the largest are dropped).

The velocity gradient G^T v lies in that column space by construction, so projecting it
(eq. 111) is the identity up to round-off for every shape (``project`` shows it; a test
asserts it).  What carries null-space content is the particle state the grid reads: the
initial state and the accumulation of L over steps with a G that changes as the particles
move.  The filter therefore projects the material's gradient-like state each step before
the P2G -- the small strain (symmetric part kept) and the spatial displacement gradient
h = I - F^-1 (F <- (I - h*)^-1) -- and recomputes the stress.  The blend with the
node-based gradient (eq. 112) is the gradient of the chosen shape: ``linear`` is zeta = 1
(MPM) and ``ddmp`` is the DDMP blend (eq. 35-39); the filter uses whatever gradient
mapping the shape defines.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.errors import BlowUpError
from petscmpm.nullspace_hats import HatCellFilter
from petscmpm.options import Option

OPTIONS = (
    Option("mpm_filter_mapping", "choice", "cell", "null-space filter: the local gradient "
           "mapping to project on -- 'cell': the multilinear (MPM, zeta = 1) gradients of the "
           "cell's own nodes at its particles (seed eq. 102 in local form); 'shape': the "
           "chosen shape's gradients at every node the cell's particles touch (exactly "
           "force-neutral, but without a null space for wide supports at few points per cell)",
           choices=("cell", "shape")),
    Option("mpm_filter_interval", "int", 1, "null-space filter: apply it every K steps "
           "(the first step always)", minimum=1),
    Option("mpm_filter_field", "choice", "state", "null-space filter: what it projects -- "
           "'state': the material's gradient-like state (strain, F), the stress recomputed "
           "from it; 'stress': the particle stress itself (seed eq. 109-111 on sigma V: the "
           "part that exerts no nodal force), for models whose stress is history, not a "
           "function of F (Tresca, Mohr-Coulomb), F untouched", choices=("state", "stress")),
    Option("mpm_filter_tol", "real", 1e-12, "null-space filter: relative pivot below which a "
           "column of the local QR counts as dependent (numerical rank)", minimum=0.0,
           maximum=1e-2, strict_min=True),
)


# ----------------------------------------------------------------- grouping
@nb.njit(cache=True)
def cells_sorted(x, lo, h, cstart, cshape):
    """Counting sort of particles by their cell among this rank's owned cells.

    Returns (order, starts): particles of local cell k are order[starts[k]:starts[k+1]].
    A point on a cell's upper face belongs to the cell below, as in ``Grid.cell_of``.
    """
    n, dim = x.shape
    ncell = 1
    for d in range(dim):
        ncell *= cshape[d]
    key = np.empty(n, dtype=np.int64)
    counts = np.zeros(ncell + 1, dtype=np.int64)
    for p in range(n):
        k = 0
        stride = 1
        for d in range(dim):
            c = int(math.floor((x[p, d] - lo[d]) / h)) - cstart[d]
            if c == cshape[d]:
                c -= 1
            if c < 0 or c >= cshape[d]:
                return np.empty(0, dtype=np.int64), np.full(1, p, dtype=np.int64)
            k += c * stride
            stride *= cshape[d]
        key[p] = k
        counts[k + 1] += 1
    for k in range(ncell):
        counts[k + 1] += counts[k]
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for p in range(n):
        order[fill[key[p]]] = p
        fill[key[p]] += 1
    return order, counts


# -------------------------------------------------------------- local QR
@nb.njit(cache=True, inline="always")
def householder_qr(A, m, k, tau, tol):
    """In-place Householder QR with column pivoting of A[:m, :k] (Golub & Van Loan 5.4.1).

    On return column j of A holds the Householder vector v_j in rows j..m-1 (H_j =
    I - tau_j v_j v_j^T); the result is the numerical rank r (pivot norms below ``tol``
    times the first one are dropped).
    """
    rank = 0
    first = 0.0
    for j in range(min(m, k)):
        # pivot: the remaining column of largest norm
        best, jb = -1.0, j
        for c in range(j, k):
            s = 0.0
            for i in range(j, m):
                s += A[i, c] * A[i, c]
            if s > best:
                best, jb = s, c
        nrm = math.sqrt(best)
        if j == 0:
            first = nrm
        if nrm <= tol * first or nrm == 0.0:
            break
        if jb != j:
            for i in range(m):
                A[i, j], A[i, jb] = A[i, jb], A[i, j]
        alpha = -nrm if A[j, j] >= 0.0 else nrm
        A[j, j] -= alpha  # v_j = a_j - alpha e_j
        vv = 0.0
        for i in range(j, m):
            vv += A[i, j] * A[i, j]
        tau[j] = 2.0 / vv
        for c in range(j + 1, k):
            s = 0.0
            for i in range(j, m):
                s += A[i, j] * A[i, c]
            s *= tau[j]
            for i in range(j, m):
                A[i, c] -= s * A[i, j]
        rank += 1
    return rank


@nb.njit(cache=True, inline="always")
def range_basis(A, m, tau, rank, Q):
    """Q[:m, :r] = Q_r = H_0 ... H_{r-1} [I_r; 0], the orthonormal basis of range(A), from
    the reflectors that ``householder_qr`` left in A."""
    for j in range(rank):
        for i in range(m):
            Q[i, j] = 0.0
        Q[j, j] = 1.0
        for r in range(j, -1, -1):
            s = 0.0
            for i in range(r, m):
                s += A[i, r] * Q[i, j]
            s *= tau[r]
            for i in range(r, m):
                Q[i, j] -= s * A[i, r]


@nb.njit(cache=True, inline="always")
def project_range(Q, m, rank, y, z):
    """y <- Q_r (Q_r^T y)  (eq. 111)."""
    for j in range(rank):
        s = 0.0
        for i in range(m):
            s += Q[i, j] * y[i]
        z[j] = s
    for i in range(m):
        s = 0.0
        for j in range(rank):
            s += Q[i, j] * z[j]
        y[i] = s


@nb.njit(cache=True, inline="always")
def _local_mapping(order, s0, npc, idx, gw, sq, dim, hats, A, nodes):
    """Fill A[:npc dim, :k] = V^1/2 G_c^T for the cell's particles; returns k.

    ``hats``: every particle of the cell shares the cell's 2^dim multilinear hats in the
    same order, and their gradients sum to zero, so the last column is minus the sum of
    the others and is left out (same range, one pivot less).  Otherwise the columns are
    the distinct nodes with a non-zero gradient, found by search."""
    nn = idx.shape[1]
    m = npc * dim
    if hats:
        k = nn - 1
        for q in range(npc):
            p = order[s0 + q]
            for e in range(k):
                for b in range(dim):
                    A[q * dim + b, e] = sq[q] * gw[p, e, b]
        return k
    k = 0
    for q in range(npc):
        p = order[s0 + q]
        for e in range(nn):
            nz = False
            for b in range(dim):
                if gw[p, e, b] != 0.0:
                    nz = True
            if not nz:
                continue
            i = idx[p, e]
            found = False
            for j in range(k):
                if nodes[j] == i:
                    found = True
                    break
            if not found:
                nodes[k] = i
                k += 1
    for q in range(m):
        for j in range(k):
            A[q, j] = 0.0
    for q in range(npc):
        p = order[s0 + q]
        for e in range(nn):
            i = idx[p, e]
            for j in range(k):
                if nodes[j] == i:
                    for b in range(dim):
                        A[q * dim + b, j] += sq[q] * gw[p, e, b]
                    break
    return k


@nb.njit(cache=True, inline="always")
def _project_rows(Q, m, rank, y, z, src, p_of, npc, dim, col, sq):
    """Project every row a of the tensors src[p, col + a dim + b] of the cell's particles."""
    for a in range(dim):
        for q in range(npc):
            for b in range(dim):
                y[q * dim + b] = sq[q] * src[p_of[q], col + a * dim + b]
        project_range(Q, m, rank, y, z)
        for q in range(npc):
            for b in range(dim):
                src[p_of[q], col + a * dim + b] = y[q * dim + b] / sq[q]


@nb.njit(cache=True, inline="always")
def _cell_weights(order, s0, npc, F, vol0, dim, sq, p_of):
    """p_of_q and sq_q = sqrt(J V^0) of the cell's particles (the V^1/2 weights); returns
    the first particle with J <= 0, or -1."""
    for q in range(npc):
        p = order[s0 + q]
        p_of[q] = p
        J = F[p, 0] if dim == 1 else F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2]
        if J <= 0.0:
            return p
        sq[q] = math.sqrt(J * vol0[p, 0])
    return -1


@nb.njit(cache=True)
def filter_cells(order, starts, idx, gw, vol0, F, T, project_f, symmetric, dim, tol, hats):
    """Project, cell by cell, every row of the tensors in T (n, k dim^2) and, if
    ``project_f``, the spatial displacement gradient h = I - F^-1 (F <- (I - h*)^-1) onto
    the column space of the cell's V^1/2-weighted gradient mapping, V = J V^0 (module doc).
    ``symmetric``: T holds symmetric tensors; the two projected off-diagonal rows are
    averaged.  Returns (cells that had a null space, first particle with det F <= 0 or -1).
    """
    nn = idx.shape[1]
    dd = dim * dim
    ntens = T.shape[1] // dd
    ncell = starts.shape[0] - 1
    gmax = 0
    for c in range(ncell):
        gmax = max(gmax, starts[c + 1] - starts[c])
    A = np.empty((gmax * dim, gmax * nn))
    Q = np.empty((gmax * dim, gmax * nn))
    tau = np.empty(gmax * nn)
    z = np.empty(gmax * nn)
    nodes = np.empty(gmax * nn, dtype=np.int64)
    y = np.empty(gmax * dim)
    sq = np.empty(gmax)
    p_of = np.empty(gmax, dtype=np.int64)
    h = np.empty((gmax, dd))
    ident = np.arange(gmax)
    with_null = 0
    for c in range(ncell):
        s0 = starts[c]
        npc = starts[c + 1] - s0
        if npc == 0:
            continue
        m = npc * dim
        bad = _cell_weights(order, s0, npc, F, vol0, dim, sq, p_of)
        if bad >= 0:
            return with_null, bad
        k = _local_mapping(order, s0, npc, idx, gw, sq, dim, hats, A, nodes)
        rank = householder_qr(A, m, k, tau, tol)
        if rank == m:  # no null space: the projection is the identity
            continue
        with_null += 1
        range_basis(A, m, tau, rank, Q)
        for t in range(ntens):
            _project_rows(Q, m, rank, y, z, T, p_of, npc, dim, t * dd, sq)
        if symmetric and dim == 2:
            for q in range(npc):
                p = p_of[q]
                for t in range(ntens):
                    off = 0.5 * (T[p, t * dd + 1] + T[p, t * dd + 2])
                    T[p, t * dd + 1] = off
                    T[p, t * dd + 2] = off
        if not project_f:
            continue
        for q in range(npc):  # h = I - F^-1
            p = p_of[q]
            if dim == 1:
                h[q, 0] = 1.0 - 1.0 / F[p, 0]
            else:
                J = F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2]
                h[q, 0] = 1.0 - F[p, 3] / J
                h[q, 1] = F[p, 1] / J
                h[q, 2] = F[p, 2] / J
                h[q, 3] = 1.0 - F[p, 0] / J
        _project_rows(Q, m, rank, y, z, h, ident, npc, dim, 0, sq)
        for q in range(npc):  # F = (I - h*)^-1
            p = p_of[q]
            if dim == 1:
                g = 1.0 - h[q, 0]
                if g <= 0.0:
                    return with_null, p
                F[p, 0] = 1.0 / g
            else:
                g0, g1, g2, g3 = 1.0 - h[q, 0], -h[q, 1], -h[q, 2], 1.0 - h[q, 3]
                d = g0 * g3 - g1 * g2
                if d <= 0.0:
                    return with_null, p
                F[p, 0], F[p, 1] = g3 / d, -g1 / d
                F[p, 2], F[p, 3] = -g2 / d, g0 / d
    return with_null, -1


@nb.njit(cache=True)
def filter_cells_stress(order, starts, idx, gw, vol0, F, S, tol, hats):
    """Project, cell by cell, the symmetric 2D stresses S (n, 4) onto the stresses that
    the cell's nodal forces can see: in Mandel form y = V^1/2 (s_xx, s_yy, sqrt2 s_xy),
    onto range(V^1/2 B) with B the strain-displacement rows (dw/dx, 0), (0, dw/dy),
    (dw/dy, dw/dx)/sqrt2 of every node (f_i = B^T V y: the removed part exerts no force,
    eq. 106-111 with the symmetry kept).  Returns (cells that had a null space, first
    particle with det F <= 0 or -1)."""
    nn = idx.shape[1]
    ncell = starts.shape[0] - 1
    gmax = 0
    for c in range(ncell):
        gmax = max(gmax, starts[c + 1] - starts[c])
    G = np.empty((gmax * 2, gmax * nn))
    A = np.empty((gmax * 3, 2 * gmax * nn))
    Q = np.empty((gmax * 3, 2 * gmax * nn))
    tau = np.empty(2 * gmax * nn)
    z = np.empty(2 * gmax * nn)
    nodes = np.empty(gmax * nn, dtype=np.int64)
    y = np.empty(gmax * 3)
    sq = np.empty(gmax)
    p_of = np.empty(gmax, dtype=np.int64)
    r2 = math.sqrt(2.0)
    with_null = 0
    for c in range(ncell):
        s0 = starts[c]
        npc = starts[c + 1] - s0
        if npc == 0:
            continue
        bad = _cell_weights(order, s0, npc, F, vol0, 2, sq, p_of)
        if bad >= 0:
            return with_null, bad
        k = _local_mapping(order, s0, npc, idx, gw, sq, 2, hats, G, nodes)
        m = 3 * npc
        for q in range(npc):
            for j in range(k):
                gx, gy = G[2 * q, j], G[2 * q + 1, j]
                A[3 * q, 2 * j], A[3 * q, 2 * j + 1] = gx, 0.0
                A[3 * q + 1, 2 * j], A[3 * q + 1, 2 * j + 1] = 0.0, gy
                A[3 * q + 2, 2 * j], A[3 * q + 2, 2 * j + 1] = gy / r2, gx / r2
        rank = householder_qr(A, m, 2 * k, tau, tol)
        if rank == m:
            continue
        with_null += 1
        range_basis(A, m, tau, rank, Q)
        for q in range(npc):
            p = order[s0 + q]
            y[3 * q] = sq[q] * S[p, 0]
            y[3 * q + 1] = sq[q] * S[p, 3]
            y[3 * q + 2] = sq[q] * r2 * 0.5 * (S[p, 1] + S[p, 2])
        project_range(Q, m, rank, y, z)
        for q in range(npc):
            p = order[s0 + q]
            S[p, 0] = y[3 * q] / sq[q]
            S[p, 3] = y[3 * q + 1] / sq[q]
            S[p, 1] = S[p, 2] = y[3 * q + 2] / (r2 * sq[q])
    return with_null, -1


class NullSpaceFilter:
    """``-mpm_filter nullspace``: the per-cell projection of the material state."""

    name = "nullspace"

    def __init__(self, reader, sim):
        reader.declare(*OPTIONS)
        self.tol = reader.get("mpm_filter_tol")
        self.mapping = reader.get("mpm_filter_mapping")
        self.interval = reader.get("mpm_filter_interval")
        self.field = reader.get("mpm_filter_field")
        # the cell mapping has a closed-form column space (nullspace_hats); the QR path
        # with the hats' gradients stays as its reference (tests switch it off)
        self.closed_form = self.mapping == "cell"
        self._closed = HatCellFilter()
        self._hats = self._hat_cache = None
        self.cells_with_null = 0  # last step, this rank
        self._none = np.zeros((0, 0))

    def describe(self):
        return {"filter": self.name, "mapping": self.mapping, "interval": self.interval,
                "field": self.field, "tol": self.tol}

    def _groups(self, sim, x):
        g = sim.grid
        cs, ce = g.owned_cells()
        order, starts = cells_sorted(x, g.lo, g.h, cs, ce - cs)
        self._check_inside(sim, int(starts[0]) if order.shape[0] == 0 and x.shape[0] else -1)
        return order, starts

    @staticmethod
    def _check_inside(sim, outside):
        """Collective: stop on every rank if one holds a particle (local index ``outside``
        >= 0) outside its own cells -- a raise on one rank alone would hang the others."""
        gid = sim.particles.flagged_id(outside)
        if gid >= 0:
            raise RuntimeError(f"null-space filter: particle id {gid} lies outside its rank's "
                               f"cells at step {sim.step_count} (migration was skipped)")

    def _hat_shape(self, sim, x, cache):
        """The cell's multilinear hats at x (the QR reference of the cell mapping)."""
        if sim.shape_name == "linear":
            return cache
        if self._hats is None:
            from petscmpm.residual import ShapeCache
            from petscmpm.shapes.linear import LinearShape

            self._hats = LinearShape(None, sim.dim, sim.ppc)
            self._hat_cache = ShapeCache(self._hats.nodes_per_particle(), sim.dim)
        self._hat_cache.resize(x.shape[0])
        self._hats.evaluate(sim.grid, x, self._hat_cache)
        return self._hat_cache

    def _run(self, sim, cache, T, project_f, symmetric):
        g = sim.grid
        with sim.particles.access("x", "vol0", "F") as (x, vol0, F):
            if self.closed_form:
                cs, ce = g.owned_cells()
                nulls, bad = self._closed(x, g.lo, g.h, cs, ce - cs, vol0, F, T, project_f,
                                          symmetric, sim.dim, self.tol)
                self._check_inside(sim, -2 - bad if bad <= -2 else -1)
                return nulls, bad
            order, starts = self._groups(sim, x)
            hats = self.mapping == "cell"
            if hats:  # the cell's multilinear hats, not the shape's
                cache = self._hat_shape(sim, x, cache)
            return filter_cells(order, starts, cache.idx, cache.gw, vol0, F, T, project_f,
                                symmetric, sim.dim, self.tol, hats)

    def _filter_stress(self, sim, cache):
        """The symmetric stress projection (``filter_cells_stress``; in 1D the stress is a
        gradient-form row, projected as such)."""
        if sim.dim == 1:
            with sim.particles.access("stress") as S:
                return self._run(sim, cache, S, False, False)
        with sim.particles.access("x", "vol0", "F", "stress") as (x, vol0, F, S):
            order, starts = self._groups(sim, x)
            hats = self.mapping == "cell"
            if hats:
                cache = self._hat_shape(sim, x, cache)
            return filter_cells_stress(order, starts, cache.idx, cache.gw, vol0, F, S,
                                       self.tol, hats)

    def project(self, sim, cache, T):
        """Project the rows of the gradient-form tensors in T (n, k dim^2) in place (the
        state is not touched); returns the number of local cells with a null space."""
        return self._run(sim, cache, T, False, False)[0]

    def apply(self, sim, cache):
        """Filter the material's gradient-like state and recompute the stress (before the
        P2G of a step, with that step's shape functions).  Collective."""
        if sim.step_count % self.interval:
            return
        parts, mat = sim.particles, sim.material
        if self.field == "stress":  # the in-plane stresses, symmetric, nothing else
            self.cells_with_null, bad = self._filter_stress(sim, cache)
            self._check_det(parts, bad, sim)
            return
        others = [f for f in mat.filtered_state if f != "F"]
        if len(others) > 1:
            raise NotImplementedError("null-space filter: one small-strain field at most")
        if others:
            with parts.access(others[0]) as T:
                nulls, bad = self._run(sim, cache, T, "F" in mat.filtered_state, True)
        else:
            nulls, bad = self._run(sim, cache, self._none[:parts.local_size],
                                   "F" in mat.filtered_state, False)
        self.cells_with_null = nulls
        self._check_det(parts, bad, sim)
        mat.update(parts, None, 0.0)

    @staticmethod
    def _check_det(parts, bad, sim):
        """Collective: stop with the particle whose det F <= 0 (local index ``bad``)."""
        bad_id = parts.flagged_id(bad)
        if bad_id >= 0:
            raise BlowUpError(f"blow-up: particle id {bad_id} has det F <= 0 before or after "
                              f"the null-space filter at step {sim.step_count}, "
                              f"t = {sim.time:.6g} s")
