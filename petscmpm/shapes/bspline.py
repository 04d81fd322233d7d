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
    base = int(math.floor(xr + 0.5)) - 1  # nearest node - 1
    for k in range(3):
        d = xr - (base + k)
        a = abs(d)
        s = 1.0 if d >= 0.0 else -1.0
        if a < 0.5:
            w[k] = 0.75 - d * d
            dw[k] = -2.0 * d
        elif a < 1.5:
            r = 1.5 - a
            w[k] = 0.5 * r * r
            dw[k] = -s * r
        else:
            w[k] = 0.0
            dw[k] = 0.0
    return base


@nb.njit(cache=True, inline="always")
def bspline3_1d(xr, ncell, param, w, dw):
    base = int(math.floor(xr)) - 1
    for k in range(4):
        d = xr - (base + k)
        a = abs(d)
        s = 1.0 if d >= 0.0 else -1.0
        if a < 1.0:
            w[k] = 2.0 / 3.0 - d * d + 0.5 * a * a * a
            dw[k] = -2.0 * d + 1.5 * s * a * a
        elif a < 2.0:
            r = 2.0 - a
            w[k] = r * r * r / 6.0
            dw[k] = -0.5 * s * r * r
        else:
            w[k] = 0.0
            dw[k] = 0.0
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
