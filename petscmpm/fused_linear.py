"""Fused explicit kernels of the linear hat (2D), with the four weights in registers.

``petscmpm.fused`` evaluates any tensor-product shape into small per-particle scratch
arrays; for the linear hat (Sulsky et al. 1994; two nodes a direction, every stencil on the
grid: ``shapes.linear.linear_1d`` clamps the base cell) the weights are four numbers and the
kernels below keep them in locals, with the stencil's node loop written out.  They do the
operations of ``fused.p2g_2d`` / ``fused.g2p_2d`` in the same order (bit-identical fields,
tests/test_fused.py); P2G without an affine momentum part, G2P without APIC's B_p
(which takes the generic kernel).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.fused import g2p_2d, particle_loads, particle_update
from petscmpm.shapes.linear import linear_1d


@nb.njit(inline="always")
def _base(xr, ncell):
    """linear_1d's cell: floor(x/h) clamped to [0, ncell - 1], and xi = x/h - base."""
    base = int(math.floor(xr))
    if base < 0:
        base = 0
    elif base > ncell - 1:
        base = ncell - 1
    return base, xr - base


@nb.njit(inline="always")
def _p2g_node(out, k, wgt, g0, g1, mp, v0, v1, vol, s00, s01, s10, s11, has_body, b0, b1):
    out[k] += wgt * mp
    out[k + 1] += wgt * mp * v0
    out[k + 2] += wgt * mp * v1
    out[k + 3] -= vol * (s00 * g0 + s01 * g1)  # f_int = -V sigma . grad w
    out[k + 4] -= vol * (s10 * g0 + s11 * g1)
    if has_body:  # else f_ext = m_i g on the grid (transfer.p2g)
        out[k + 5] += wgt * mp * b0
        out[k + 6] += wgt * mp * b1


@nb.njit(cache=True)
def p2g_linear(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
               stress, body, gravity, out):
    """fused.p2g_linear without an affine part: P2G of [m, m v, f_int, f_ext] (flat arrays,
    7 values a node) with the linear hats.  Returns the first stray particle or -1 and
    the largest det F_p."""
    n = mass.shape[0]
    nloc = out.shape[0] // 7
    inv_h = 1.0 / h
    lo0 = lo[0]
    lo1 = lo[1]
    has_body = body.shape[0] == 2 * n
    gx = gsize[0]
    jmax = 1.0
    for p in range(n):
        bx, xi = _base((x[2 * p] - lo0) * inv_h, ncell[0])
        by, eta = _base((x[2 * p + 1] - lo1) * inv_h, ncell[1])
        node0 = (bx - gstart[0]) + (by - gstart[1]) * gx
        if node0 < 0 or node0 + 1 + gx >= nloc:
            return p, jmax
        wx0, wx1 = 1.0 - xi, xi
        wy0, wy1 = 1.0 - eta, eta
        mp, v0, v1, s00, s01, s10, s11, vol, J = particle_loads(p, mass, v, stress, vol0, F)
        jmax = max(jmax, J)  # the largest dilation (the explicit steppers' wave speed)
        b0 = gravity[0] + (body[2 * p] if has_body else 0.0)  # g + b
        b1 = gravity[1] + (body[2 * p + 1] if has_body else 0.0)
        # nodes (a, b) in fused.p2g_2d's order; dN/dxi = -1, +1
        k = 7 * node0
        _p2g_node(out, k, wx0 * wy0, -1.0 * wy0 * inv_h, wx0 * -1.0 * inv_h, mp, v0, v1,
                  vol, s00, s01, s10, s11, has_body, b0, b1)
        _p2g_node(out, k + 7, wx1 * wy0, 1.0 * wy0 * inv_h, wx1 * -1.0 * inv_h, mp, v0,
                  v1, vol, s00, s01, s10, s11, has_body, b0, b1)
        k = 7 * (node0 + gx)
        _p2g_node(out, k, wx0 * wy1, -1.0 * wy1 * inv_h, wx0 * 1.0 * inv_h, mp, v0,
                  v1, vol, s00, s01, s10, s11, has_body, b0, b1)
        _p2g_node(out, k + 7, wx1 * wy1, 1.0 * wy1 * inv_h, wx1 * 1.0 * inv_h, mp,
                  v0, v1, vol, s00, s01, s10, s11, has_body, b0, b1)
    return -1, jmax


@nb.njit(inline="always")
def _gather(grid, k, wgt, g0, g1, acc):
    """acc += [w v0, w a0, w v1, w a1, v0 g0, v0 g1, v1 g0, v1 g1] of the node at grid[k:]
    (the order of fused.g2p_2d's sums)."""
    u0 = grid[k]
    u1 = grid[k + 1]
    return (acc[0] + wgt * u0, acc[1] + wgt * grid[k + 2], acc[2] + wgt * u1,
            acc[3] + wgt * grid[k + 3], acc[4] + u0 * g0, acc[5] + u0 * g1, acc[6] + u1 * g0,
            acc[7] + u1 * g1)


@nb.njit(cache=True)
def g2p_linear(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
               stress0, home):
    """fused.g2p_2d for the linear hat: velocity, position, L or the material update (flat
    arrays); with APIC's B_p (``B`` not None) the generic kernel."""
    if B is not None:
        return g2p_2d(linear_1d, 2, False, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                      dt, flip, v, L, B, elastic, stress0, home)
    n = x.shape[0] // 2
    inv_h = 1.0 / h
    lo0 = lo[0]
    lo1 = lo[1]
    gx = gsize[0]
    bad = -1
    bad_stress = -1
    vmax = 0.0
    imax = 0
    away = 0
    for p in range(n):
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        bx, xi = _base((x0 - lo0) * inv_h, ncell[0])
        by, eta = _base((x1 - lo1) * inv_h, ncell[1])
        node0 = (bx - gstart[0]) + (by - gstart[1]) * gx
        wx0, wx1 = 1.0 - xi, xi
        wy0, wy1 = 1.0 - eta, eta
        acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        k = gw * node0
        acc = _gather(grid, k, wx0 * wy0, -1.0 * wy0 * inv_h, wx0 * -1.0 * inv_h, acc)
        acc = _gather(grid, k + gw, wx1 * wy0, 1.0 * wy0 * inv_h, wx1 * -1.0 * inv_h, acc)
        k = gw * (node0 + gx)
        acc = _gather(grid, k, wx0 * wy1, -1.0 * wy1 * inv_h, wx0 * 1.0 * inv_h, acc)
        acc = _gather(grid, k + gw, wx1 * wy1, 1.0 * wy1 * inv_h, wx1 * 1.0 * inv_h, acc)
        sv0, sa0, sv1, sa1, l00, l01, l10, l11 = acc
        bad, vmax, imax, bad_stress, away = particle_update(
            p, x0, x1, sv0, sa0, sv1, sa1, l00, l01, l10, l11, dt, flip, x, v, L, elastic,
            stress0, home, bad, vmax, imax, bad_stress, away)
    return bad, np.sqrt(vmax), imax, bad_stress, away
