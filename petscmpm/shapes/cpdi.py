"""CPDI1: convected particle domain interpolation with parallelogram domains (seed eq. 28-31;
Sadeghirad, Brannon & Burghardt 2011).

The domain is spanned by r1 = F r1^0 and r2 = F r2^0 (r = F r^0 in 1D); the initial half
vectors live in the particle field ``domain0`` (r1^0 = (l0, 0), r2^0 = (0, l0),
l0 = h/(2 ppc), for particles seeded per cell, or whatever the case seeds, e.g. polar
cells).  Weights and gradients come from the linear hats N_i at the 2^dim corners x_c:
    S_ip = (1/2^dim) sum_c N_i(x_c)
    1D:  grad S_ip = [N_i(x_p + r) - N_i(x_p - r)] / V,          V = 2 r
    2D:  grad S_ip = {[N_i(x1) - N_i(x3)] a + [N_i(x2) - N_i(x4)] b},  V = 4 |r1 x r2|,
         a = (r1y - r2y, r2x - r1x)/V,  b = (r1y + r2y, -r1x - r2x)/V,
with corners x1 = x_p - r1 - r2, x2 = x_p + r1 - r2, x3 = x_p + r1 + r2, x4 = x_p - r1 + r2.
    3D (parallelepipeds, 8 corners x_c = x_p + s1 r1 + s2 r2 + s3 r3, s_k = -/+1):
         grad S_ip = sum_c N_i(x_c) g_c,  g_c = sum_k s_k (r_k+1 x r_k+2) / V,
         V = 8 r1 . (r2 x r3)
(the divergence theorem on the domain with N bilinear on each face: each corner carries a
quarter of the area vectors 4 r_k+1 x r_k+2 of its three faces; sum_c g_c = 0 and
sum_c x_c (x) g_c = I, so constants and linear fields are reproduced).
The cache holds one entry per (corner, node): node ids repeat and P2G/G2P simply add them.
A corner outside the grid uses the hats of the nearest cell (linear extension); corners may
lie up to ``-mpm_cpdi_reach`` cells from the particle's cell (ghost width reach + 1).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.errors import BlowUpError
from petscmpm.options import Option

OPTIONS = (
    Option("mpm_cpdi_reach", "int", 2, "cpdi1: how many cells a domain corner may lie from "
           "the particle's cell (sets the ghost width, reach + 1)", minimum=1, maximum=8),
)


@nb.njit(cache=True, inline="always")
def _cell(xc, lo, inv_h, ncell):
    """The cell of coordinate xc (clamped to the grid) and the local coordinate in it; inv_h
    = 1/h (a multiplication: the division made the fused CPDI1 kernels 5-10 % slower)."""
    xr = (xc - lo) * inv_h
    b = int(math.floor(xr))
    if b < 0:
        b = 0
    elif b > ncell - 1:
        b = ncell - 1
    return b, xr - b


@nb.njit(cache=True, inline="always")
def _corner_entries_2d(cx, cy, weight, gx, gy, lo, inv_h, ncell, gstart, gsize, idx, w, gw,
                       k):
    """The 4 (corner, node) entries of one corner: w = weight N_i(x_c), grad = N_i(x_c) g.
    Returns the next entry index and the corner's cell (for the reach check)."""
    bxc, xi = _cell(cx, lo[0], inv_h, ncell[0])
    byc, eta = _cell(cy, lo[1], inv_h, ncell[1])
    for jb in range(2):
        ny = (1.0 - eta) if jb == 0 else eta
        for ia in range(2):
            nx = (1.0 - xi) if ia == 0 else xi
            N = nx * ny
            idx[k] = (bxc + ia - gstart[0]) + (byc + jb - gstart[1]) * gsize[0]
            w[k] = weight * N
            gw[k, 0] = N * gx
            gw[k, 1] = N * gy
            k += 1
    return k, bxc, byc


@nb.njit(cache=True, inline="always")
def _corner_entries_3d(xc, weight, g, lo, inv_h, ncell, gstart, gsize, idx, w, gw, k, pc):
    """The 8 (corner, node) entries of one 3D corner ``xc`` (w = weight N_i(x_c), grad =
    N_i(x_c) g); returns the next entry index and the corner's largest cell distance from
    the particle's cell ``pc``."""
    b0, f0 = _cell(xc[0], lo[0], inv_h, ncell[0])
    b1, f1 = _cell(xc[1], lo[1], inv_h, ncell[1])
    b2, f2 = _cell(xc[2], lo[2], inv_h, ncell[2])
    far = max(abs(b0 - pc[0]), abs(b1 - pc[1]), abs(b2 - pc[2]))
    for kc in range(2):
        nz = (1.0 - f2) if kc == 0 else f2
        for jb in range(2):
            ny = (1.0 - f1) if jb == 0 else f1
            for ia in range(2):
                N = ((1.0 - f0) if ia == 0 else f0) * ny * nz
                idx[k] = (b0 + ia - gstart[0]) + gsize[0] * (
                    (b1 + jb - gstart[1]) + (b2 + kc - gstart[2]) * gsize[1])
                w[k] = weight * N
                gw[k, 0] = N * g[0]
                gw[k, 1] = N * g[1]
                gw[k, 2] = N * g[2]
                k += 1
    return k, far


@nb.njit(cache=True)
def cpdi1_evaluate_3d(x, F, R0, lo, h, ncell, gstart, gsize, reach, idx, w, gw):
    """``cpdi1_evaluate`` for parallelepiped domains (module doc, 3D)."""
    inv_h = 1.0 / h
    n = x.shape[0]
    bad = -1
    r = np.empty((3, 3))  # r[k] = F r_k^0 (r_k^0 the columns of R0)
    cr = np.empty((3, 3))  # cr[k] = r_k+1 x r_k+2
    xc = np.empty(3)
    g = np.empty(3)
    pc = np.empty(3, dtype=np.int64)
    for p in range(n):
        for k in range(3):
            for a in range(3):
                s = 0.0
                for b in range(3):
                    s += F[p, 3 * a + b] * R0[p, 3 * b + k]
                r[k, a] = s
        for k in range(3):
            u, v = r[(k + 1) % 3], r[(k + 2) % 3]
            cr[k, 0] = u[1] * v[2] - u[2] * v[1]
            cr[k, 1] = u[2] * v[0] - u[0] * v[2]
            cr[k, 2] = u[0] * v[1] - u[1] * v[0]
        V = 8.0 * (r[0, 0] * cr[0, 0] + r[0, 1] * cr[0, 1] + r[0, 2] * cr[0, 2])
        for a in range(3):
            pc[a], _ = _cell(x[p, a], lo[a], inv_h, ncell[a])
        k = 0
        for c in range(8):
            s0 = 1.0 if c & 1 else -1.0
            s1 = 1.0 if c & 2 else -1.0
            s2 = 1.0 if c & 4 else -1.0
            for a in range(3):
                xc[a] = x[p, a] + s0 * r[0, a] + s1 * r[1, a] + s2 * r[2, a]
                g[a] = (s0 * cr[0, a] + s1 * cr[1, a] + s2 * cr[2, a]) / V
            k, far = _corner_entries_3d(xc, 0.125, g, lo, inv_h, ncell, gstart, gsize, idx[p],
                                        w[p], gw[p], k, pc)
            if far > reach and bad < 0:
                bad = p
    return bad


@nb.njit(cache=True)
def cpdi1_evaluate(x, F, R0, lo, h, ncell, gstart, gsize, reach, idx, w, gw):
    """Fill the (corner, node) entries; returns the first particle whose corner lies more
    than ``reach`` cells away from its own cell (outside the ghost layer), or -1."""
    inv_h = 1.0 / h
    n, dim = x.shape
    bad = -1
    cx = np.empty((4, 2))
    coef = np.empty((4, 2))
    for p in range(n):
        if dim == 1:
            r = F[p, 0] * R0[p, 0]
            V = 2.0 * r
            k = 0
            pc, _ = _cell(x[p, 0], lo[0], inv_h, ncell[0])
            for c in range(2):
                xc = x[p, 0] + (r if c == 1 else -r)
                b, xi = _cell(xc, lo[0], inv_h, ncell[0])
                if abs(b - pc) > reach and bad < 0:
                    bad = p
                g = (1.0 if c == 1 else -1.0) / V
                for a in range(2):
                    N = (1.0 - xi) if a == 0 else xi
                    idx[p, k] = b + a - gstart[0]
                    w[p, k] = 0.5 * N
                    gw[p, k, 0] = N * g
                    k += 1
        else:
            # r_k = F r_k^0 with R0 = [r1^0 r2^0] stored row-major (r1 = column 0)
            r1x = F[p, 0] * R0[p, 0] + F[p, 1] * R0[p, 2]
            r1y = F[p, 2] * R0[p, 0] + F[p, 3] * R0[p, 2]
            r2x = F[p, 0] * R0[p, 1] + F[p, 1] * R0[p, 3]
            r2y = F[p, 2] * R0[p, 1] + F[p, 3] * R0[p, 3]
            V = 4.0 * abs(r1x * r2y - r1y * r2x)
            ax, ay = (r1y - r2y) / V, (r2x - r1x) / V
            bx, by = (r1y + r2y) / V, (-r1x - r2x) / V
            cx[0, 0], cx[0, 1] = x[p, 0] - r1x - r2x, x[p, 1] - r1y - r2y
            cx[1, 0], cx[1, 1] = x[p, 0] + r1x - r2x, x[p, 1] + r1y - r2y
            cx[2, 0], cx[2, 1] = x[p, 0] + r1x + r2x, x[p, 1] + r1y + r2y
            cx[3, 0], cx[3, 1] = x[p, 0] - r1x + r2x, x[p, 1] - r1y + r2y
            coef[0, 0], coef[0, 1] = ax, ay
            coef[1, 0], coef[1, 1] = bx, by
            coef[2, 0], coef[2, 1] = -ax, -ay
            coef[3, 0], coef[3, 1] = -bx, -by
            pcx, _ = _cell(x[p, 0], lo[0], inv_h, ncell[0])
            pcy, _ = _cell(x[p, 1], lo[1], inv_h, ncell[1])
            k = 0
            for c in range(4):
                k, bxc, byc = _corner_entries_2d(cx[c, 0], cx[c, 1], 0.25, coef[c, 0],
                                                 coef[c, 1], lo, inv_h, ncell, gstart, gsize,
                                                 idx[p], w[p], gw[p], k)
                if (abs(bxc - pcx) > reach or abs(byc - pcy) > reach) and bad < 0:
                    bad = p
    return bad


@nb.njit(cache=True)
def cpdi1_corners(x, F, R0, out):
    """Corners x_p -/+ r (1D) or x1..x4 of the module doc (2D), r_k = F r_k^0."""
    n, dim = x.shape
    for p in range(n):
        if dim == 1:
            r = F[p, 0] * R0[p, 0]
            out[p, 0, 0] = x[p, 0] - r
            out[p, 1, 0] = x[p, 0] + r
            continue
        r1x = F[p, 0] * R0[p, 0] + F[p, 1] * R0[p, 2]
        r1y = F[p, 2] * R0[p, 0] + F[p, 3] * R0[p, 2]
        r2x = F[p, 0] * R0[p, 1] + F[p, 1] * R0[p, 3]
        r2y = F[p, 2] * R0[p, 1] + F[p, 3] * R0[p, 3]
        for c, s1, s2 in ((0, -1.0, -1.0), (1, 1.0, -1.0), (2, 1.0, 1.0), (3, -1.0, 1.0)):
            out[p, c, 0] = x[p, 0] + s1 * r1x + s2 * r2x
            out[p, c, 1] = x[p, 1] + s1 * r1y + s2 * r2y


class CPDI1Shape:
    name = "cpdi1"
    dims = (1, 2, 3)  # -mpm_dim values (petscmpm.dimensions); CPDI2 is 2D

    def __init__(self, reader, dim, ppc):
        reader.declare(*OPTIONS)
        self.dim = dim
        self.ppc = ppc
        self.reach = reader.get("mpm_cpdi_reach")
        self.stencil_width = self.reach + 1  # a corner's cell and its upper node
        self._r = np.zeros((0, 4))  # the fused kernels' half vectors (param)

    def fields(self):
        from petscmpm.particles import REAL

        return [("domain0", self.dim * self.dim, REAL)]

    def initialize(self, particles, grid, domains=None):
        """Initial domain half vectors: the case's (n, dim, dim), or l0 I per cell seeding."""
        with particles.access("domain0") as d0:
            if domains is None:
                d0[:] = (0.5 * grid.h / self.ppc * np.eye(self.dim)).reshape(-1)
            else:
                d0[:] = domains.reshape(d0.shape)

    def nodes_per_particle(self) -> int:
        return 4 ** self.dim  # 2^dim corners x 2^dim nodes

    corners_per_particle = property(lambda self: 2 ** self.dim)

    def corner_points(self, particles, x, out):
        """Domain corners into out (n, 2^dim, dim): x_p -/+ r1 -/+ r2 with r_k = F r_k^0."""
        with particles.access("F", "domain0") as (F, R0):
            cpdi1_corners(x, F, R0, out)

    def param(self, grid, particles):
        """The fused kernels' parameter (petscmpm.fused_cpdi, 2D): the current half vectors
        r_k = F r_k^0 (n, 4), after the reach check of ``evaluate``."""
        from petscmpm import fused, fused_cpdi

        n = particles.local_size
        if self._r.shape[0] != n:
            self._r = np.zeros((n, 4))
        with particles.access("x", "F", "domain0") as (x, F, R0):
            bad = fused_cpdi.half_vectors(fused.flat(x), fused.flat(F), fused.flat(R0),
                                          grid.lo, grid.h, grid.ncells_array, self.reach,
                                          self._r)
        self._check_reach(particles.flagged_id(bad))
        return self._r

    def _check_reach(self, bad_id):
        if bad_id >= 0:
            raise BlowUpError(f"cpdi1: particle id {bad_id} has a domain corner more than "
                              f"{self.reach} cells from its centre (stretched beyond the "
                              "ghost layer); raise -mpm_cpdi_reach")

    def evaluate(self, grid, x, cache, particles=None):
        kernel = cpdi1_evaluate_3d if self.dim == 3 else cpdi1_evaluate
        with particles.access("F", "domain0") as (F, R0):
            bad = kernel(x, F, R0, grid.lo, grid.h,
                                 np.asarray(grid.ncells, dtype=np.int64), grid.ghost_start,
                                 grid.ghost_size, self.reach, cache.idx, cache.w, cache.gw)
        self._check_reach(particles.flagged_id(bad))


# ------------------------------------------------------------------------ CPDI2
@nb.njit(cache=True, inline="always")
def _jac(xs, xi, eta):
    """det of the isoparametric map of the quadrilateral with corners xs (4, 2) at (xi, eta);
    corner local coordinates (-1,-1), (1,-1), (1,1), (-1,1)."""
    dxdxi = 0.25 * ((1 - eta) * (xs[1, 0] - xs[0, 0]) + (1 + eta) * (xs[2, 0] - xs[3, 0]))
    dydxi = 0.25 * ((1 - eta) * (xs[1, 1] - xs[0, 1]) + (1 + eta) * (xs[2, 1] - xs[3, 1]))
    dxdeta = 0.25 * ((1 - xi) * (xs[3, 0] - xs[0, 0]) + (1 + xi) * (xs[2, 0] - xs[1, 0]))
    dydeta = 0.25 * ((1 - xi) * (xs[3, 1] - xs[0, 1]) + (1 + xi) * (xs[2, 1] - xs[1, 1]))
    return dxdxi * dydeta - dxdeta * dydxi


@nb.njit(cache=True)
def cpdi2_evaluate(x, corners, lo, h, ncell, gstart, gsize, reach, idx, w, gw):
    """CPDI2 (Sadeghirad et al. 2013; seed eq. 32-34) for quadrilateral domains given by
    their corners (n, 8), counter-clockwise:
        S_ip = sum_a w_a N_i(x_a),  w_a = 1/4 + (J1 xi_a + J2 eta_a) / (12 J0)
        grad S_ip = 1/(2V) sum_a N_i(x_a) (y_{a+1} - y_{a-1}, x_{a-1} - x_{a+1}),  V = 4 J0
    with |J| = J0 + J1 xi + J2 eta the (bilinear-map) Jacobian; w_a integrates the corner's
    bilinear function over the domain, the gradient is the exact boundary integral of N
    interpolated linearly along the edges.  Returns the first bad particle or -1."""
    inv_h = 1.0 / h
    n = x.shape[0]
    bad = -1
    xs = np.empty((4, 2))
    loc = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    for p in range(n):
        for a in range(4):
            xs[a, 0] = corners[p, 2 * a]
            xs[a, 1] = corners[p, 2 * a + 1]
        J0 = _jac(xs, 0.0, 0.0)
        J1 = 0.5 * (_jac(xs, 1.0, 0.0) - _jac(xs, -1.0, 0.0))
        J2 = 0.5 * (_jac(xs, 0.0, 1.0) - _jac(xs, 0.0, -1.0))
        V = 4.0 * J0
        if not V > 0.0 and bad < 0:
            bad = p
        pcx, _ = _cell(x[p, 0], lo[0], inv_h, ncell[0])
        pcy, _ = _cell(x[p, 1], lo[1], inv_h, ncell[1])
        k = 0
        for a in range(4):
            wa = 0.25 + (J1 * loc[a, 0] + J2 * loc[a, 1]) / (12.0 * J0)
            an, ap = (a + 1) % 4, (a + 3) % 4
            gx = (xs[an, 1] - xs[ap, 1]) / (2.0 * V)
            gy = (xs[ap, 0] - xs[an, 0]) / (2.0 * V)
            k, bxc, byc = _corner_entries_2d(xs[a, 0], xs[a, 1], wa, gx, gy, lo, inv_h,
                                             ncell, gstart, gsize, idx[p], w[p], gw[p], k)
            if (abs(bxc - pcx) > reach or abs(byc - pcy) > reach) and bad < 0:
                bad = p
    return bad


@nb.njit(cache=True)
def advect_corners(corners, lo, h, ncell, gstart, gsize, grid, col, scale):
    """x_a += scale * sum_i N_i(x_a) grid[i, col:col+2] for every corner (linear hats)."""
    inv_h = 1.0 / h
    n = corners.shape[0]
    for p in range(n):
        for a in range(4):
            cx, cy = corners[p, 2 * a], corners[p, 2 * a + 1]
            bxc, xi = _cell(cx, lo[0], inv_h, ncell[0])
            byc, eta = _cell(cy, lo[1], inv_h, ncell[1])
            ux = 0.0
            uy = 0.0
            for jb in range(2):
                ny = (1.0 - eta) if jb == 0 else eta
                for ia in range(2):
                    nx = (1.0 - xi) if ia == 0 else xi
                    i = (bxc + ia - gstart[0]) + (byc + jb - gstart[1]) * gsize[0]
                    ux += nx * ny * grid[i, col]
                    uy += nx * ny * grid[i, col + 1]
            corners[p, 2 * a] = cx + scale * ux
            corners[p, 2 * a + 1] = cy + scale * uy


class CPDI2Shape(CPDI1Shape):
    """Quadrilateral domains whose four corners move with the grid velocity (2D only)."""

    dims = (1, 2)

    name = "cpdi2"
    param = None  # no fused kernels (the corners move with the grid): the cache

    def __init__(self, reader, dim, ppc):
        super().__init__(reader, dim, ppc)
        if dim != 2:
            from petscmpm.errors import UserError

            raise UserError("option -mpm_shape: value 'cpdi2' is not allowed with -mpm_dim 1; "
                            "in 1D CPDI2 is CPDI1 (use cpdi1)")

    def fields(self):
        from petscmpm.particles import REAL

        return [("corners", 8, REAL)]

    def initialize(self, particles, grid, domains=None):
        """Corners x -/+ r1 -/+ r2 (counter-clockwise) from the initial half vectors."""
        with particles.access("x", "corners") as (x, c):
            n = x.shape[0]
            if domains is None:
                R0 = np.tile(0.5 * grid.h / self.ppc * np.eye(2), (n, 1, 1))
            else:
                R0 = domains
            r1, r2 = R0[:, :, 0], R0[:, :, 1]
            for a, (s1, s2) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
                c[:, 2 * a:2 * a + 2] = x + s1 * r1 + s2 * r2

    def evaluate(self, grid, x, cache, particles=None):
        with particles.access("corners") as corners:
            bad = cpdi2_evaluate(x, corners, grid.lo, grid.h,
                                 np.asarray(grid.ncells, dtype=np.int64), grid.ghost_start,
                                 grid.ghost_size, self.reach, cache.idx, cache.w, cache.gw)
        bad_id = particles.flagged_id(bad)
        if bad_id >= 0:
            raise BlowUpError(f"cpdi2: particle id {bad_id} has an inverted domain or a "
                              f"corner more than {self.reach} cells from its centre; raise "
                              "-mpm_cpdi_reach or reduce the time step")

    def corner_points(self, particles, x, out):
        """The tracked corners into out (n, 4, 2)."""
        with particles.access("corners") as c:
            out[:] = c.reshape(-1, 4, 2)

    def advect(self, sim, grid_local, col, scale):
        """Move the corners with the grid field (velocity times dt, or a displacement)."""
        g = sim.grid
        with sim.particles.access("corners") as c:
            advect_corners(c, g.lo, g.h, np.asarray(g.ncells, dtype=np.int64), g.ghost_start,
                           g.ghost_size, grid_local, col, scale)
