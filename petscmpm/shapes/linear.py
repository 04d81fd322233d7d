"""Linear (standard MPM) hat functions, Sulsky et al. (1994); seed §2.1."""

from __future__ import annotations

import math

import numba as nb

from petscmpm.shapes.tensor import TensorShape, tensor_evaluate


@nb.njit(cache=True, inline="always")
def linear_1d(xr, ncell, param, w, dw):
    """N_0 = 1 - xi, N_1 = xi on the cell holding the particle (xi in [0, 1])."""
    base = int(math.floor(xr))
    if base < 0:
        base = 0
    elif base > ncell - 1:
        base = ncell - 1
    xi = xr - base
    w[0] = 1.0 - xi
    w[1] = xi
    dw[0] = -1.0
    dw[1] = 1.0
    return base


@nb.njit(cache=True)
def evaluate_linear(x, lo, h, ncell, gstart, gsize, param, idx, w, gw):
    """Tensor-product linear hats of every particle (tensor.tensor_evaluate)."""
    tensor_evaluate(linear_1d, 2, False, x, lo, h, ncell, gstart, gsize, param, idx, w,
                    gw)


class LinearShape(TensorShape):
    name = "linear"
    npd = 2
    stencil_width = 1
    evaluator = staticmethod(evaluate_linear)
