"""Closed-form null-space projection for the cell (multilinear hat) mapping (seed eq. 109-111).

With ``-mpm_filter_mapping cell`` the local mapping of a cell is V^1/2 G_c^T with the
gradients of the cell's own 2^dim hats, so its column space is known in closed form:
the gradients of the multilinear functions a + b xi + c eta + d xi eta on the cell
(xi, eta in [0, 1] the local coordinates), i.e. per row of a particle tensor

    1D: span{1}                         -> y* = the V-weighted cell mean of y;
    2D: span{(1, 0), (0, 1), (eta, xi)} -> y* = mean(y) + c (eta - eta_m, xi - xi_m),

with the third basis vector centred on the V-weighted means (eta_m, xi_m) so that the three
are orthogonal in the V inner product and
    c = sum V [(eta - eta_m) y_x + (xi - xi_m) y_y] / D,
    D = sum V [(eta - eta_m)^2 + (xi - xi_m)^2].
It is the same orthogonal projection Q_r Q_r^T as the Householder QR of ``nullspace``
(a test checks both to round-off), without the sort by cell and the per-cell
factorisation: two passes over the particles, one gathering per-cell moments, one
writing the projections.  The 2D moments are accumulated with the weighted incremental
(West 1979) updates of mean, variance and covariance, which keeps D and the covariances
accurate to round-off even for clustered points, where the raw sums would cancel.  The
third direction counts as dependent (rank 2: one point per cell, coincident points) when
sqrt(D / sum V) <= tol, the analogue of the QR's relative pivot test.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


# The helpers take and return scalars only: an array argument costs a reference-count
# increment and decrement per call, which in these loops is slower than the arithmetic.
@nb.njit(cache=True, inline="always")
def _locate(xd, lo, inv_h, start, size):
    """(cell index along one axis among the owned cells, local coordinate - 1/2), or
    (-1, 0) outside them; a point on the upper face belongs to the cell below."""
    s = (xd - lo) * inv_h - start
    c = int(math.floor(s))
    if c == size:
        c -= 1
    if c < 0 or c >= size:
        return -1, 0.0
    return c, s - c - 0.5


@nb.njit(cache=True, inline="always")
def _spatial_gradient(f0, f1, f2, f3):
    """det F and h = I - F^-1 of a 2D F (row-major)."""
    J = f0 * f3 - f1 * f2
    iJ = 1.0 / J if J > 0.0 else 0.0
    return J, 1.0 - f3 * iJ, f1 * iJ, f2 * iJ, 1.0 - f0 * iJ


@nb.njit(cache=True, inline="always")
def _deformation_gradient(h0, h1, h2, h3):
    """(det, F = (I - h)^-1) of a 2D h; det <= 0 flags a projected h with no valid F."""
    g0, g1, g2, g3 = 1.0 - h0, -h1, -h2, 1.0 - h3
    det = g0 * g3 - g1 * g2
    i = 1.0 / det if det > 0.0 else 0.0
    return det, g3 * i, -g1 * i, -g2 * i, g0 * i


@nb.njit(cache=True, fastmath={"contract"})  # fused multiply-adds: 12 % faster
def _filter_1d(x, lo, inv_h, cstart, cshape, vol0, F, T, project_f, W):
    """1D: every value of T (n, k) and h = 1 - 1/F replaced by its cell's V-weighted mean.
    W (cells, >= 2 + rows) is the per-cell workspace: count, sum V, row sums."""
    n = x.shape[0]
    nt = T.shape[1] if T.shape[0] else 0
    W[:] = 0.0
    lo0, start, size = lo[0], cstart[0], cshape[0]
    with_null = 0
    for p in range(n):
        k, _ = _locate(x[p, 0], lo0, inv_h, start, size)
        if k < 0:
            return 0, -2 - p
        J = F[p, 0]
        if J <= 0.0:
            return 0, p
        V = J * vol0[p, 0]
        W[k, 0] += 1.0
        if W[k, 0] == 2.0:
            with_null += 1
        W[k, 1] += V
        for r in range(nt):
            W[k, 2 + r] += V * T[p, r]
        if project_f:
            W[k, 2 + nt] += V * (1.0 - 1.0 / J)
    for p in range(n):
        k, _ = _locate(x[p, 0], lo0, inv_h, start, size)
        if W[k, 0] < 2.0:  # one point: full column rank, the projection is the identity
            continue
        iS = 1.0 / W[k, 1]
        for r in range(nt):
            T[p, r] = W[k, 2 + r] * iS
        if project_f:
            g = 1.0 - W[k, 2 + nt] * iS  # F = 1 / (1 - h*)
            if g <= 0.0:
                return with_null, p
            F[p, 0] = 1.0 / g
    return with_null, -1


@nb.njit(cache=True, fastmath={"contract"})  # fused multiply-adds: 12 % faster
def _filter_2d(x, lo, inv_h, cstart, cshape, vol0, F, T, project_f, symmetric, tol, W):
    """2D: rows of T (n, 4 k) and of h = I - F^-1 projected on span{(1,0), (0,1), (eta, xi)}
    of their cell (module doc).  W (cells, >= 5 + 3 rows) is the per-cell workspace:
    count, sum V, mean (xi, eta), D, then per row (T's, then h's) the means
    (y_x, y_y) and the covariance (one array: a cell's moments share cache lines, which
    halves the time against separate arrays; indexed as W[k, j], since a row view per
    point costs more than the arithmetic)."""
    n = x.shape[0]
    nrow_t = 2 * (T.shape[1] // 4) if T.shape[0] else 0
    nrow = nrow_t + (2 if project_f else 0)
    jh = 5 + 3 * nrow_t  # h's two rows in W
    lo0, lo1, s0, s1, n0, n1 = lo[0], lo[1], cstart[0], cstart[1], cshape[0], cshape[1]
    tol2 = tol * tol
    W[:] = 0.0
    with_null = 0
    for p in range(n):
        c0, e0 = _locate(x[p, 0], lo0, inv_h, s0, n0)
        c1, e1 = _locate(x[p, 1], lo1, inv_h, s1, n1)
        if c0 < 0 or c1 < 0:
            return 0, -2 - p
        J, h0, h1, h2, h3 = _spatial_gradient(F[p, 0], F[p, 1], F[p, 2], F[p, 3])
        if J <= 0.0:
            return 0, p
        V = J * vol0[p, 0]
        k = c0 + n0 * c1
        W[k, 0] += 1.0
        if W[k, 0] == 2.0:
            with_null += 1
        W[k, 1] += V
        f = V / W[k, 1]  # weighted incremental updates (West 1979)
        d0, d1 = e0 - W[k, 2], e1 - W[k, 3]
        W[k, 2] += f * d0
        W[k, 3] += f * d1
        W[k, 4] += V * (d0 * (e0 - W[k, 2]) + d1 * (e1 - W[k, 3]))
        for r in range(nrow):
            if r < nrow_t:
                yx, yy = T[p, 2 * r], T[p, 2 * r + 1]
            elif r == nrow_t:
                yx, yy = h0, h1
            else:
                yx, yy = h2, h3
            j = 5 + 3 * r
            W[k, j] += f * (yx - W[k, j])
            W[k, j + 1] += f * (yy - W[k, j + 1])
            # x components pair with eta, y components with xi: grad(xi eta) = (eta, xi)
            W[k, j + 2] += V * (d1 * (yx - W[k, j]) + d0 * (yy - W[k, j + 1]))
    for p in range(n):
        c0, e0 = _locate(x[p, 0], lo0, inv_h, s0, n0)
        c1, e1 = _locate(x[p, 1], lo1, inv_h, s1, n1)
        k = c0 + n0 * c1
        if W[k, 0] < 2.0:  # one point: full column rank, the projection is the identity
            continue
        # the third basis vector at this point over its squared norm D (0: dependent)
        iD = 1.0 / W[k, 4] if W[k, 4] > tol2 * W[k, 1] else 0.0
        ex, ey = (e1 - W[k, 3]) * iD, (e0 - W[k, 2]) * iD
        for r in range(nrow_t):
            j = 5 + 3 * r
            T[p, 2 * r] = W[k, j] + W[k, j + 2] * ex
            T[p, 2 * r + 1] = W[k, j + 1] + W[k, j + 2] * ey
        if symmetric:
            for t in range(0, 2 * nrow_t, 4):
                off = 0.5 * (T[p, t + 1] + T[p, t + 2])
                T[p, t + 1] = off
                T[p, t + 2] = off
        if project_f:
            det, F[p, 0], F[p, 1], F[p, 2], F[p, 3] = _deformation_gradient(
                W[k, jh] + W[k, jh + 2] * ex, W[k, jh + 1] + W[k, jh + 2] * ey,
                W[k, jh + 3] + W[k, jh + 5] * ex, W[k, jh + 4] + W[k, jh + 5] * ey)
            if det <= 0.0:
                return with_null, p
    return with_null, -1


class HatCellFilter:
    """The closed-form projection with its per-cell workspace, kept between calls (fresh
    zeroed pages cost as much as the arithmetic)."""

    def __init__(self):
        self._work = np.zeros((0, 0))

    def __call__(self, x, lo, hc, cstart, cshape, vol0, F, T, project_f, symmetric, dim,
                 tol):
        """Project every row of the tensors T (n, k dim^2) and, if ``project_f``, of
        h = I - F^-1 (F <- (I - h*)^-1) onto the column space of each owned cell's
        V-weighted hat-gradient mapping, V = J V^0 (module doc).  ``symmetric``: T holds
        symmetric tensors; the two projected off-diagonal rows are averaged.  Returns
        (cells that had a null space, first local particle with det F <= 0 (p) or outside
        this rank's cells (-2 - p), or -1)."""
        cells = int(np.prod(cshape))
        rows = (T.shape[1] // dim if T.shape[0] else 0) + (dim if project_f else 0)
        cols = 2 + rows if dim == 1 else 5 + 3 * rows
        if self._work.shape[0] != cells or self._work.shape[1] < cols:
            self._work = np.zeros((cells, cols))
        if dim == 1:
            return _filter_1d(x, lo, 1.0 / hc, cstart, cshape, vol0, F, T, project_f,
                              self._work)
        return _filter_2d(x, lo, 1.0 / hc, cstart, cshape, vol0, F, T, project_f, symmetric,
                          tol, self._work)
