"""Null-space filter by local QR on each cell (seed §4.2.2, eq. 102-112; Gritton et al. 2017).

The internal force is f = G (sigma V) (eq. 103-104): G maps the particles' stress-volume
products to the nodes, and its transpose gives the particle velocity gradients,
L = G^T v (eq. 105).  Particle values in null(G) exert no force: the grid cannot see
them, so nothing on the grid ever corrects them (the ringing of eq. 106-108).

What is projected.  For every cell, the local mapping G_c couples the particles inside the
cell to every node they touch (all of them, so that sum_c G_c = G and the filter keeps the
nodal forces of the global mapping).  A particle tensor field T whose row a,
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
from petscmpm.options import Option

OPTIONS = (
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
    times the first one are dropped).  Q_r = H_0 ... H_{r-1} [I_r; 0] spans range(A).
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
def project_range(A, m, tau, rank, y):
    """y <- Q_r Q_r^T y (eq. 111) with the reflectors that ``householder_qr`` left in A."""
    for j in range(rank):  # z = H_{r-1} ... H_0 y
        s = 0.0
        for i in range(j, m):
            s += A[i, j] * y[i]
        s *= tau[j]
        for i in range(j, m):
            y[i] -= s * A[i, j]
    for i in range(rank, m):  # keep the column-space coordinates only
        y[i] = 0.0
    for j in range(rank - 1, -1, -1):  # y = H_0 ... H_{r-1} z
        s = 0.0
        for i in range(j, m):
            s += A[i, j] * y[i]
        s *= tau[j]
        for i in range(j, m):
            y[i] -= s * A[i, j]


@nb.njit(cache=True)
def filter_cells(order, starts, idx, gw, vol, T, dim, tol):
    """Project every row of every tensor in T (n, ntens*dim*dim) onto the column space of
    its cell's V^1/2-weighted gradient mapping (see the module doc).  Returns the number of
    cells whose mapping had a null space."""
    nn = idx.shape[1]
    dd = dim * dim
    ntens = T.shape[1] // dd
    ncell = starts.shape[0] - 1
    gmax = 0
    for c in range(ncell):
        gmax = max(gmax, starts[c + 1] - starts[c])
    mmax = gmax * dim
    kmax = gmax * nn
    A = np.empty((mmax, kmax))
    tau = np.empty(kmax)
    nodes = np.empty(kmax, dtype=np.int64)
    y = np.empty(mmax)
    sq = np.empty(gmax)
    with_null = 0
    for c in range(ncell):
        s0, s1 = starts[c], starts[c + 1]
        npc = s1 - s0
        if npc == 0:
            continue
        m = npc * dim
        # the nodes this cell's particles touch (non-zero gradient)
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
            sq[q] = math.sqrt(vol[p])
            for e in range(nn):
                i = idx[p, e]
                for j in range(k):
                    if nodes[j] == i:
                        for b in range(dim):
                            A[q * dim + b, j] += sq[q] * gw[p, e, b]
                        break
        rank = householder_qr(A, m, k, tau, tol)
        if rank == m:  # no null space: the projection is the identity
            continue
        with_null += 1
        for t in range(ntens):
            for a in range(dim):
                col = t * dd + a * dim
                for q in range(npc):
                    p = order[s0 + q]
                    for b in range(dim):
                        y[q * dim + b] = sq[q] * T[p, col + b]
                project_range(A, m, tau, rank, y)
                for q in range(npc):
                    p = order[s0 + q]
                    for b in range(dim):
                        T[p, col + b] = y[q * dim + b] / sq[q]
    return with_null


# ------------------------------------------------ state <-> gradient form
@nb.njit(cache=True)
def spatial_gradient_of_f(F, dim, out, col):
    """out[:, col:col+dim^2] = h = I - F^-1 (the spatial displacement gradient); returns the
    index of the first particle with det F <= 0, or -1."""
    for p in range(F.shape[0]):
        if dim == 1:
            if F[p, 0] <= 0.0:
                return p
            out[p, col] = 1.0 - 1.0 / F[p, 0]
        else:
            J = F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2]
            if J <= 0.0:
                return p
            out[p, col + 0] = 1.0 - F[p, 3] / J
            out[p, col + 1] = F[p, 1] / J
            out[p, col + 2] = F[p, 2] / J
            out[p, col + 3] = 1.0 - F[p, 0] / J
    return -1


@nb.njit(cache=True)
def f_from_spatial_gradient(T, col, dim, F):
    """F = (I - h)^-1 from h in T[:, col:col+dim^2]; returns the first particle whose
    I - h is singular or inverts orientation (det <= 0), or -1."""
    for p in range(F.shape[0]):
        if dim == 1:
            g = 1.0 - T[p, col]
            if g <= 0.0:
                return p
            F[p, 0] = 1.0 / g
        else:
            g0, g1 = 1.0 - T[p, col], -T[p, col + 1]
            g2, g3 = -T[p, col + 2], 1.0 - T[p, col + 3]
            d = g0 * g3 - g1 * g2
            if d <= 0.0:
                return p
            F[p, 0], F[p, 1] = g3 / d, -g1 / d
            F[p, 2], F[p, 3] = -g2 / d, g0 / d
    return -1


@nb.njit(cache=True)
def current_volume(vol0, F, dim, out):
    """V_p = J_p V_p^0."""
    for p in range(F.shape[0]):
        J = F[p, 0] if dim == 1 else F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2]
        out[p] = J * vol0[p, 0]


class NullSpaceFilter:
    """``-mpm_filter nullspace``: the per-cell projection of the material state."""

    name = "nullspace"

    def __init__(self, reader, sim):
        reader.declare(*OPTIONS)
        self.tol = reader.get("mpm_filter_tol")
        self.cells_with_null = 0  # last step, this rank
        self._T = np.zeros((0, 0))

    def describe(self):
        return {"filter": self.name, "tol": self.tol}

    def _groups(self, sim, x):
        g = sim.grid
        cs, ce = g.owned_cells()
        order, starts = cells_sorted(x, g.lo, g.h, cs, ce - cs)
        if order.shape[0] == 0 and x.shape[0]:
            raise RuntimeError(f"null-space filter: local particle {int(starts[0])} lies "
                               "outside this rank's cells (migration was skipped)")
        return order, starts

    def project(self, sim, cache, T):
        """Project the rows of the gradient-form tensors in T (n, k dim^2) in place;
        returns the number of local cells that had a null space.  Collective-free."""
        parts = sim.particles
        with parts.access("x", "vol0", "F") as (x, vol0, F):
            order, starts = self._groups(sim, x)
            vol = np.empty(x.shape[0])
            current_volume(vol0, F, sim.dim, vol)
        return filter_cells(order, starts, cache.idx, cache.gw, vol, T, sim.dim, self.tol)

    def apply(self, sim, cache):
        """Filter the material's gradient-like state and recompute the stress (before the
        P2G of a step, with that step's shape functions).  Collective."""
        step, time = sim.step_count, sim.time
        parts, dim, mat = sim.particles, sim.dim, sim.material
        dd = dim * dim
        names = mat.filtered_state
        n = parts.local_size
        if self._T.shape != (n, len(names) * dd):
            self._T = np.zeros((n, len(names) * dd))
        T = self._T
        bad = -1
        with parts.access(*names) as views:
            views = views if len(names) > 1 else (views,)
            for k, (name, view) in enumerate(zip(names, views, strict=True)):
                if name == "F":
                    bad = max(bad, spatial_gradient_of_f(view, dim, T, k * dd))
                else:
                    T[:, k * dd:(k + 1) * dd] = view
        self._raise_if(sim, bad, "a deformation gradient with det F <= 0", step, time)
        self.cells_with_null = self.project(sim, cache, T)
        with parts.access(*names) as views:
            views = views if len(names) > 1 else (views,)
            for k, (name, view) in enumerate(zip(names, views, strict=True)):
                if name == "F":
                    bad = max(bad, f_from_spatial_gradient(T, k * dd, dim, view))
                else:  # a symmetric strain stays symmetric: average the two projected rows
                    view[:] = T[:, k * dd:(k + 1) * dd]
                    if dim == 2:
                        view[:, 1] = view[:, 2] = 0.5 * (view[:, 1] + view[:, 2])
        self._raise_if(sim, bad, "a filtered deformation gradient with det F <= 0", step, time)
        mat.update(parts, None, 0.0)

    def _raise_if(self, sim, local_bad, what, step, time):
        bad_id = sim.particles.flagged_id(local_bad)
        if bad_id >= 0:
            raise BlowUpError(f"blow-up: particle id {bad_id} has {what} at step {step}, "
                              f"t = {time:.6g} s (null-space filter)")
