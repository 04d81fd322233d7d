"""uGIMP: generalized interpolation with undeformed particle domains.

Bardenhagen & Kober (2004); seed §2.2 (eq. 20-24).  The particle's characteristic function
(half-width l_p = h / (2 ppc), fixed) is convolved with the linear hat, giving a C1
piecewise-quadratic weight of support |x - x_i| < h + l_p.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.shapes.tensor import TensorShape, tensor_evaluate


@nb.njit(cache=True, inline="always")
def gimp_weight(d, lp):
    """uGIMP weight S(d) and dS/dd; d = (x_p - x_i)/h, half-width lp, both in cell units."""
    a = abs(d)
    s = 1.0 if d >= 0.0 else -1.0
    if a < lp:
        return 1.0 - (d * d + lp * lp) / (2.0 * lp), -d / lp
    if a < 1.0 - lp:
        return 1.0 - a, -s
    if a < 1.0 + lp:
        r = 1.0 + lp - a
        return r * r / (4.0 * lp), -s * r / (2.0 * lp)
    return 0.0, 0.0


@nb.njit(cache=True)
def gimp_1d(xr, ncell, lp, w, dw):
    """Three nodes per direction cover the support when lp <= 1/2.  Not inlined by numba
    (LLVM inlines the call): numba's inlining of a function that takes arrays and
    branches leaves reference counting in the caller's particle loop (the fused uGIMP P2G
    16 % slower, docs/performance.md)."""
    base = int(math.floor(xr - lp))
    for k in range(3):
        wk, dk = gimp_weight(xr - (base + k), lp)
        w[k] = wk
        dw[k] = dk
    return base


@nb.njit(cache=True)
def evaluate_gimp(x, lo, h, ncell, gstart, gsize, param, idx, w, gw):
    """Tensor-product uGIMP functions of every particle (tensor.tensor_evaluate)."""
    tensor_evaluate(gimp_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, idx, w,
                    gw)


class UGIMPShape(TensorShape):
    name = "ugimp"
    npd = 3
    stencil_width = 2
    evaluator = staticmethod(evaluate_gimp)

    def param(self, grid, particles):
        # half particle width in cell units: l_p / h = 1 / (2 ppc)
        return np.full((1, self.dim), 0.5 / self.ppc)
