"""cpGIMP: GIMP with the particle domain convected by the deformation (seed eq. 25-27).

The half-width of the particle's box in direction d is l_d = l_0 F_dd (``cpgimp``, seed
eq. 25; Wallstedt & Guilkey 2008) or l_0 U_dd with U the right stretch tensor of the polar
decomposition F = R U (``cpgimp_stretch``, eq. 26-27; Charlton et al. 2017), l_0 = h/(2 ppc).
The weight is the hat convolved with the box for any l (no l <= h/2 restriction):
    S(d) = [M(d + l) - M(d - l)] / (2 l),   dS/dd = [N(d + l) - N(d - l)] / (2 l),
with N the hat and M its antiderivative (cell units).  A box wider than a cell (l > h) would
need more than 4 nodes per direction and stops the run naming the particle.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.errors import BlowUpError
from petscmpm.shapes.tensor import TensorShape, tensor_evaluate


@nb.njit(cache=True, inline="always")
def _hat(s):
    a = abs(s)
    return 1.0 - a if a < 1.0 else 0.0


@nb.njit(cache=True, inline="always")
def _hat_integral(s):
    if s <= -1.0:
        return 0.0
    if s <= 0.0:
        return 0.5 * (1.0 + s) * (1.0 + s)
    if s <= 1.0:
        return 1.0 - 0.5 * (1.0 - s) * (1.0 - s)
    return 1.0


@nb.njit(cache=True, inline="always")
def cpgimp_1d(xr, ncell, lp, w, dw):
    """Four nodes per direction cover the support |x_p - x_i| < h + l for l < h."""
    base = int(math.floor(xr - lp))
    inv = 0.5 / lp
    for k in range(4):
        d = xr - (base + k)
        w[k] = (_hat_integral(d + lp) - _hat_integral(d - lp)) * inv
        dw[k] = (_hat(d + lp) - _hat(d - lp)) * inv
    return base


@nb.njit(cache=True)
def _half_widths(F, l0s, stretch, out):
    """l_d = l0_d F_dd, or l0_d U_dd with U = sqrt(F^T F) (closed form for 2x2); ``l0s`` is
    (1, dim) shared or (n, dim) per particle (cell units).  Returns the index of the first
    particle with l_d >= 1 or l_d <= 0, or -1."""
    n, dd = F.shape
    dim = 1 if dd == 1 else 2
    bad = -1
    for p in range(n):
        row = p if l0s.shape[0] == n else 0
        if dim == 1:
            l0 = l0s[row, 0]
            out[p, 0] = l0 * abs(F[p, 0]) if stretch else l0 * F[p, 0]
        elif not stretch:
            out[p, 0] = l0s[row, 0] * F[p, 0]
            out[p, 1] = l0s[row, 1] * F[p, 3]
        else:
            c00 = F[p, 0] * F[p, 0] + F[p, 2] * F[p, 2]
            c11 = F[p, 1] * F[p, 1] + F[p, 3] * F[p, 3]
            c01 = F[p, 0] * F[p, 1] + F[p, 2] * F[p, 3]
            s = math.sqrt(max(c00 * c11 - c01 * c01, 0.0))
            t = math.sqrt(c00 + c11 + 2.0 * s)
            out[p, 0] = l0s[row, 0] * (c00 + s) / t
            out[p, 1] = l0s[row, 1] * (c11 + s) / t
        if bad < 0:
            for d in range(dim):
                if not (0.0 < out[p, d] < 1.0):
                    bad = p
    return bad


@nb.njit(cache=True)
def evaluate_cpgimp(x, lo, h, ncell, gstart, gsize, param, idx, w, gw):
    """Tensor-product cpGIMP functions of every particle (tensor.tensor_evaluate)."""
    tensor_evaluate(cpgimp_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, idx, w,
                    gw)


class CPGIMPShape(TensorShape):
    name = "cpgimp"
    dims = (1, 2)  # the stretch of the particle domain from F is plane (petscmpm.dimensions)
    npd = 4
    stencil_width = 3
    evaluator = staticmethod(evaluate_cpgimp)
    stretch = False

    def __init__(self, reader, dim, ppc):
        super().__init__(reader, dim, ppc)
        self._lp = np.zeros((0, dim))

    def fields(self):
        from petscmpm.particles import REAL

        return [("gimp_l0", self.dim, REAL)]  # initial half-widths [m]

    def initialize(self, particles, grid, domains=None):
        """Initial half-widths: h/(2 ppc), or for case-seeded domains (half vectors) the
        square of the same area, sqrt(|det R0|) (the box cannot rotate with the cell)."""
        with particles.access("gimp_l0") as l0:
            if domains is None:
                l0[:] = 0.5 * grid.h / self.ppc
            else:
                half = np.sqrt(np.abs(np.linalg.det(domains))) if self.dim == 2 \
                    else np.abs(domains[:, 0, 0])
                l0[:] = half[:, None]

    def param(self, grid, particles):
        n = particles.local_size
        if self._lp.shape[0] != n:
            self._lp = np.zeros((n, self.dim))
        with particles.access("F", "gimp_l0") as (F, l0):
            bad = _half_widths(F, l0 / grid.h, self.stretch, self._lp)
        bad_id = particles.flagged_id(bad)
        if bad_id >= 0:
            raise BlowUpError(f"{self.name}: particle id {bad_id} has a domain half-width "
                              "outside (0, h): stretched more than 2 ppc times, or inverted")
        return self._lp


class CPGIMPStretchShape(CPGIMPShape):
    name = "cpgimp_stretch"
    stretch = True
