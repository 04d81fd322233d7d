"""Uniform quadratic and cubic B-splines centred on the grid nodes (Steffen, Kirby &
Berzins 2008; seed §2.2.5).

In cell units, d = (x_p - x_i)/h:
    quadratic: N = 3/4 - d^2 (|d| < 1/2),  (3/2 - |d|)^2 / 2 (1/2 <= |d| < 3/2)
    cubic:     N = 2/3 - d^2 + |d|^3/2 (|d| < 1),  (2 - |d|)^3 / 6 (1 <= |d| < 2)
Boundary treatment: the basis function centred one node beyond a face is extrapolated
linearly onto the two nearest nodes (x_-1 = 2 x_0 - x_1: weight 2 N_-1 to node 0, -N_-1 to
node 1; shapes/tensor.py: reflect), which keeps partition of unity, the zero gradient sum
and linear reproduction up to the face.  The weight -N_-1 is negative but small (>= -1/8
for quadratic, -1/6 for cubic).
"""

from __future__ import annotations

import math

import numba as nb

from petscmpm.shapes.tensor import TensorShape, tensor_evaluate


@nb.njit(cache=True, inline="always")
def bspline2_1d(xr, ncell, param, w, dw):
    # the three nodes around the nearest one, f = xr - nearest in [-1/2, 1/2): d = f + 1,
    # f, f - 1, so the pieces are fixed (branch-free: an inlined helper that takes arrays
    # and branches keeps numba's reference counting in the caller's loop, petscmpm.fused)
    base = int(math.floor(xr + 0.5)) - 1  # nearest node - 1
    f = xr - (base + 1)
    r0 = 0.5 - f  # 3/2 - |d| of node base
    r2 = 0.5 + f  # of node base + 2
    w[0] = 0.5 * r0 * r0
    w[1] = 0.75 - f * f
    w[2] = 0.5 * r2 * r2
    dw[0] = -r0
    dw[1] = -2.0 * f
    dw[2] = r2
    return base


@nb.njit(cache=True, inline="always")
def bspline3_1d(xr, ncell, param, w, dw):
    # f = xr - floor(xr) in [0, 1): d = f + 1, f, f - 1, f - 2 on the four nodes, each in a
    # fixed piece (branch-free, as bspline2_1d)
    base = int(math.floor(xr)) - 1
    f = xr - (base + 1)
    g = 1.0 - f  # |d| of node base + 2, and 2 - |d| of node base
    w[0] = g * g * g / 6.0
    w[1] = 2.0 / 3.0 - f * f + 0.5 * f * f * f
    w[2] = 2.0 / 3.0 - g * g + 0.5 * g * g * g
    w[3] = f * f * f / 6.0
    dw[0] = -0.5 * g * g
    dw[1] = -2.0 * f + 1.5 * f * f
    dw[2] = 2.0 * g - 1.5 * g * g
    dw[3] = 0.5 * f * f
    return base


@nb.njit(cache=True)
def evaluate_bspline2(x, lo, h, ncell, gstart, gsize, param, idx, w, gw):
    """Tensor-product quadratic B-splines of every particle (tensor.tensor_evaluate)."""
    tensor_evaluate(bspline2_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, idx, w,
                    gw)


class BSpline2Shape(TensorShape):
    name = "bspline2"
    npd = 3
    stencil_width = 2
    evaluator = staticmethod(evaluate_bspline2)


@nb.njit(cache=True)
def evaluate_bspline3(x, lo, h, ncell, gstart, gsize, param, idx, w, gw):
    """Tensor-product cubic B-splines of every particle (tensor.tensor_evaluate)."""
    tensor_evaluate(bspline3_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, idx, w,
                    gw)


class BSpline3Shape(TensorShape):
    name = "bspline3"
    npd = 4
    stencil_width = 2
    evaluator = staticmethod(evaluate_bspline3)
