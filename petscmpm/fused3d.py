"""Fused explicit kernels in 3D: the tensor-product shape functions evaluated inside P2G
and G2P (petscmpm.fused's 2D kernels, one dimension up).

The shape-cache path writes a node id, a weight and a 3-gradient for each of a particle's
npd^3 nodes (8 for the linear hat, 27 for uGIMP and the quadratic B-spline, 64 for the
cubic: 40 B a node, 320 B to 2.5 kB a particle) once a step and reads them twice; these
kernels evaluate the 1D kernels (``shapes/*``) of the three directions into six short
scratch arrays and scatter or gather on the way.
They do transfer.p2g's and transfer.g2p_blend's operations in their order: a weight is
wx_a (wy_b wz_c), its gradient (dwx_a (wy_b wz_c), (wx_a dwy_b) wz_c, (wx_a wy_b) dwz_c) / h
(shapes/tensor.py's 3D loop), the nodes in the cache's order (x fastest) -- bit-identical
fields (tests/test_fused.py), except APIC's D_p = sum_i w_ip r r^T, summed direction by
direction here (equal to round-off).  No material update in the G2P pass (the material
runs after it on the stored L_p).  Arrays flat, as in petscmpm.fused.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm.shapes.bspline import bspline2_1d, bspline3_1d
from petscmpm.shapes.gimp import gimp_1d
from petscmpm.shapes.linear import linear_1d
from petscmpm.shapes.tensor import reflect
from petscmpm.transfer import AFFINE_APIC, AFFINE_APIC_GRADIENT, AFFINE_GIVEN, AFFINE_NONE


@nb.njit(inline="always")
def _axis(w1d, fold, xr, nc, prm, wk, dwk):
    """The 1D weights of one direction (and the fold at the faces); the base node."""
    base = w1d(xr, nc, prm, wk, dwk)
    if fold:
        reflect(base, nc, wk, dwk)
    return base


@nb.njit(inline="always")
def _moments(npd, inside, base, nc, lo, h, xp, wk):
    """(sum w, sum w r, sum w r^2) of one direction's weights, r = x_i - x_p, over the
    nodes on the grid."""
    m0 = m1 = m2 = 0.0
    for a in range(npd):
        if inside or 0 <= base + a <= nc:  # off the grid: zero weight
            r = lo + h * (base + a) - xp
            m0 += wk[a]
            m1 += wk[a] * r
            m2 += wk[a] * r * r
    return m0, m1, m2


@nb.njit(inline="always")
def p2g_3d(w1d, npd, fold, x, lo, h, ncell, gstart, gsize, param, mass, v, affine,
           affine_kind, vol0, F, stress, body, gravity, out):
    """transfer.p2g (both blocks, the velocity, no affine part) in 3D with the weights of
    ``w1d`` evaluated on the way; ``out`` the nodes' [m, m v, f_int, f_ext] (10 values a
    node).  ``affine`` None (no affine momentum part) or the particles' B_p (APIC), L_p or
    C_p of ``affine_kind``.  Returns the first stray particle or -1, and the largest det
    F_p (at least 1)."""
    n = mass.shape[0]
    nloc = out.shape[0] // 10
    inv_h = 1.0 / h
    lo0, lo1, lo2 = lo[0], lo[1], lo[2]
    nc0, nc1, nc2 = ncell[0], ncell[1], ncell[2]
    shared = param.shape[0] != n or n == 1
    has_body = body.shape[0] == 3 * n
    wx, dwx = np.empty(npd), np.empty(npd)
    wy, dwy = np.empty(npd), np.empty(npd)
    wz, dwz = np.empty(npd), np.empty(npd)
    gx, gy = gsize[0], gsize[1]
    span = (npd - 1) * (1 + gx + gx * gy)  # last node of the stencil relative to its first
    jmax = 1.0
    for p in range(n):
        r = 0 if shared else p
        bx = _axis(w1d, fold, (x[3 * p] - lo0) * inv_h, nc0, param[r, 0], wx, dwx)
        by = _axis(w1d, fold, (x[3 * p + 1] - lo1) * inv_h, nc1, param[r, 1], wy, dwy)
        bz = _axis(w1d, fold, (x[3 * p + 2] - lo2) * inv_h, nc2, param[r, 2], wz, dwz)
        inside = bx >= 0 and by >= 0 and bz >= 0 and bx + npd - 1 <= nc0 \
            and by + npd - 1 <= nc1 and bz + npd - 1 <= nc2
        node0 = (bx - gstart[0]) + gx * ((by - gstart[1]) + gy * (bz - gstart[2]))
        if inside and (node0 < 0 or node0 + span >= nloc):
            return p, jmax
        q = 9 * p
        # V_p = det F_p V_p^0 (transfer.det's 3D cofactor expansion)
        J = (F[q] * (F[q + 4] * F[q + 8] - F[q + 5] * F[q + 7])
             - F[q + 1] * (F[q + 3] * F[q + 8] - F[q + 5] * F[q + 6])
             + F[q + 2] * (F[q + 3] * F[q + 7] - F[q + 4] * F[q + 6]))
        vol = vol0[p] * J
        jmax = max(jmax, J)  # the largest dilation (the explicit steppers' wave speed)
        mp = mass[p]
        v0, v1, v2 = v[3 * p], v[3 * p + 1], v[3 * p + 2]
        s00, s01, s02 = stress[q], stress[q + 1], stress[q + 2]
        s10, s11, s12 = stress[q + 3], stress[q + 4], stress[q + 5]
        s20, s21, s22 = stress[q + 6], stress[q + 7], stress[q + 8]
        b0 = gravity[0] + (body[3 * p] if has_body else 0.0)  # g + b
        b1 = gravity[1] + (body[3 * p + 1] if has_body else 0.0)
        b2 = gravity[2] + (body[3 * p + 2] if has_body else 0.0)
        x0, x1, x2 = x[3 * p], x[3 * p + 1], x[3 * p + 2]
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = 0.0
        if affine is not None:
            a00, a01, a02 = affine[q], affine[q + 1], affine[q + 2]
            a10, a11, a12 = affine[q + 3], affine[q + 4], affine[q + 5]
            a20, a21, a22 = affine[q + 6], affine[q + 7], affine[q + 8]
        c00 = c01 = c02 = c10 = c11 = c12 = c20 = c21 = c22 = 0.0
        if affine is None:  # pruned at compile time (no affine part)
            pass
        elif affine_kind == AFFINE_APIC:
            # C = B D^-1, D = sum_i w_ip r r^T (transfer.apic_c) by direction: with w =
            # wx_a wy_b wz_c, D_00 = sum wx r0^2 sum wy sum wz, D_01 = sum wx r0 sum wy r1
            # sum wz, ... (3 npd terms instead of npd^3; the same sums to round-off)
            sx0, sx1, sx2 = _moments(npd, inside, bx, nc0, lo0, h, x0, wx)
            sy0, sy1, sy2 = _moments(npd, inside, by, nc1, lo1, h, x1, wy)
            sz0, sz1, sz2 = _moments(npd, inside, bz, nc2, lo2, h, x2, wz)
            d00, d11, d22 = sx2 * sy0 * sz0, sx0 * sy2 * sz0, sx0 * sy0 * sz2
            d01, d02, d12 = sx1 * sy1 * sz0, sx1 * sy0 * sz1, sx0 * sy1 * sz1
            # the symmetric inverse by cofactors
            k00 = d11 * d22 - d12 * d12
            k01 = d02 * d12 - d01 * d22
            k02 = d01 * d12 - d02 * d11
            det_d = d00 * k00 + d01 * k01 + d02 * k02
            i00, i01, i02 = k00 / det_d, k01 / det_d, k02 / det_d
            i11 = (d00 * d22 - d02 * d02) / det_d
            i12 = (d01 * d02 - d00 * d12) / det_d
            i22 = (d00 * d11 - d01 * d01) / det_d
            c00 = a00 * i00 + a01 * i01 + a02 * i02
            c01 = a00 * i01 + a01 * i11 + a02 * i12
            c02 = a00 * i02 + a01 * i12 + a02 * i22
            c10 = a10 * i00 + a11 * i01 + a12 * i02
            c11 = a10 * i01 + a11 * i11 + a12 * i12
            c12 = a10 * i02 + a11 * i12 + a12 * i22
            c20 = a20 * i00 + a21 * i01 + a22 * i02
            c21 = a20 * i01 + a21 * i11 + a22 * i12
            c22 = a20 * i02 + a21 * i12 + a22 * i22
        for c in range(npd):
            for b in range(npd):
                wyz = wy[b] * wz[c]
                for a in range(npd):
                    if not (inside or (0 <= bx + a <= nc0 and 0 <= by + b <= nc1
                                       and 0 <= bz + c <= nc2)):
                        continue  # off the grid: the cache pads it with zero weight
                    i = node0 + a + gx * (b + gy * c)
                    if not inside and (i < 0 or i >= nloc):
                        return p, jmax
                    wgt = wx[a] * wyz
                    g0 = dwx[a] * wyz * inv_h
                    g1 = wx[a] * dwy[b] * wz[c] * inv_h
                    g2 = wx[a] * wy[b] * dwz[c] * inv_h
                    k = 10 * i
                    out[k] += wgt * mp
                    out[k + 1] += wgt * mp * v0
                    out[k + 2] += wgt * mp * v1
                    out[k + 3] += wgt * mp * v2
                    # the affine part of the momentum (after the velocity's, as transfer.p2g)
                    if affine is None:
                        pass
                    elif affine_kind == AFFINE_APIC_GRADIENT:
                        out[k + 1] += mp * (a00 * g0 + a01 * g1 + a02 * g2)
                        out[k + 2] += mp * (a10 * g0 + a11 * g1 + a12 * g2)
                        out[k + 3] += mp * (a20 * g0 + a21 * g1 + a22 * g2)
                    elif affine_kind != AFFINE_NONE:
                        r0 = lo0 + h * (bx + a) - x0
                        r1 = lo1 + h * (by + b) - x1
                        r2 = lo2 + h * (bz + c) - x2
                        if affine_kind == AFFINE_GIVEN:
                            c00, c01, c02, c10, c11, c12, c20, c21, c22 = \
                                a00, a01, a02, a10, a11, a12, a20, a21, a22
                        out[k + 1] += wgt * mp * (c00 * r0 + c01 * r1 + c02 * r2)
                        out[k + 2] += wgt * mp * (c10 * r0 + c11 * r1 + c12 * r2)
                        out[k + 3] += wgt * mp * (c20 * r0 + c21 * r1 + c22 * r2)
                    out[k + 4] -= vol * (s00 * g0 + s01 * g1 + s02 * g2)  # -V sigma . grad w
                    out[k + 5] -= vol * (s10 * g0 + s11 * g1 + s12 * g2)
                    out[k + 6] -= vol * (s20 * g0 + s21 * g1 + s22 * g2)
                    if has_body:  # else f_ext = m_i g on the grid (transfer.p2g)
                        out[k + 7] += wgt * mp * b0
                        out[k + 8] += wgt * mp * b1
                        out[k + 9] += wgt * mp * b2
    return -1, jmax


@nb.njit(inline="always")
def g2p_3d(w1d, npd, fold, x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L,
           B, elastic, stress0, home):
    """transfer.g2p_blend with L_p and explicit.speed_check in one pass in 3D, the weights
    evaluated on the way, and transfer.apic_b's B_p unless ``B`` is None; ``grid``:
    ``gw`` >= 6 values a node, [v^{n+1}, a, ...].  ``elastic`` and ``stress0`` are None
    (the material runs after the pass on the stored L_p); ``home`` = (lo0, lo1, lo2, hi0,
    hi1, hi2) as in fused.particle_update.  Returns (first non-finite particle or -1,
    max |v_p|, its particle, -1, the new positions not strictly inside ``home``)."""
    n = x.shape[0] // 3
    inv_h = 1.0 / h
    lo0, lo1, lo2 = lo[0], lo[1], lo[2]
    nc0, nc1, nc2 = ncell[0], ncell[1], ncell[2]
    shared = param.shape[0] != n or n == 1
    wx, dwx = np.empty(npd), np.empty(npd)
    wy, dwy = np.empty(npd), np.empty(npd)
    wz, dwz = np.empty(npd), np.empty(npd)
    gx, gy = gsize[0], gsize[1]
    bad = -1
    vmax = 0.0
    imax = 0
    away = 0
    for p in range(n):
        r = 0 if shared else p
        x0, x1, x2 = x[3 * p], x[3 * p + 1], x[3 * p + 2]
        bx = _axis(w1d, fold, (x0 - lo0) * inv_h, nc0, param[r, 0], wx, dwx)
        by = _axis(w1d, fold, (x1 - lo1) * inv_h, nc1, param[r, 1], wy, dwy)
        bz = _axis(w1d, fold, (x2 - lo2) * inv_h, nc2, param[r, 2], wz, dwz)
        inside = bx >= 0 and by >= 0 and bz >= 0 and bx + npd - 1 <= nc0 \
            and by + npd - 1 <= nc1 and bz + npd - 1 <= nc2
        node0 = (bx - gstart[0]) + gx * ((by - gstart[1]) + gy * (bz - gstart[2]))
        sv0 = sv1 = sv2 = sa0 = sa1 = sa2 = 0.0
        l00 = l01 = l02 = l10 = l11 = l12 = l20 = l21 = l22 = 0.0
        b00 = b01 = b02 = b10 = b11 = b12 = b20 = b21 = b22 = 0.0
        for c in range(npd):
            for b in range(npd):
                wyz = wy[b] * wz[c]
                for a in range(npd):
                    if not (inside or (0 <= bx + a <= nc0 and 0 <= by + b <= nc1
                                       and 0 <= bz + c <= nc2)):
                        continue
                    k = gw * (node0 + a + gx * (b + gy * c))
                    wgt = wx[a] * wyz
                    g0 = dwx[a] * wyz * inv_h
                    g1 = wx[a] * dwy[b] * wz[c] * inv_h
                    g2 = wx[a] * wy[b] * dwz[c] * inv_h
                    u0, u1, u2 = grid[k], grid[k + 1], grid[k + 2]
                    sv0 += wgt * u0
                    sv1 += wgt * u1
                    sv2 += wgt * u2
                    sa0 += wgt * grid[k + 3]
                    sa1 += wgt * grid[k + 4]
                    sa2 += wgt * grid[k + 5]
                    l00 += u0 * g0
                    l01 += u0 * g1
                    l02 += u0 * g2
                    l10 += u1 * g0
                    l11 += u1 * g1
                    l12 += u1 * g2
                    l20 += u2 * g0
                    l21 += u2 * g1
                    l22 += u2 * g2
                    if B is not None:  # B_p = sum_i w_ip v_i (x_i - x_p)^T, old position
                        r0 = lo0 + h * (bx + a) - x0
                        r1 = lo1 + h * (by + b) - x1
                        r2 = lo2 + h * (bz + c) - x2
                        b00 += wgt * u0 * r0
                        b01 += wgt * u0 * r1
                        b02 += wgt * u0 * r2
                        b10 += wgt * u1 * r0
                        b11 += wgt * u1 * r1
                        b12 += wgt * u1 * r2
                        b20 += wgt * u2 * r0
                        b21 += wgt * u2 * r1
                        b22 += wgt * u2 * r2
        q = 9 * p
        if B is not None:
            B[q], B[q + 1], B[q + 2] = b00, b01, b02
            B[q + 3], B[q + 4], B[q + 5] = b10, b11, b12
            B[q + 6], B[q + 7], B[q + 8] = b20, b21, b22
        L[q], L[q + 1], L[q + 2] = l00, l01, l02
        L[q + 3], L[q + 4], L[q + 5] = l10, l11, l12
        L[q + 6], L[q + 7], L[q + 8] = l20, l21, l22
        # v <- flip (v + dt S a) + (1 - flip) S v^{n+1};  x <- x + dt S v^{n+1} (seed eq. 14)
        u0 = flip * (v[3 * p] + dt * sa0) + (1.0 - flip) * sv0
        u1 = flip * (v[3 * p + 1] + dt * sa1) + (1.0 - flip) * sv1
        u2 = flip * (v[3 * p + 2] + dt * sa2) + (1.0 - flip) * sv2
        v[3 * p], v[3 * p + 1], v[3 * p + 2] = u0, u1, u2
        xn0 = x0 + dt * sv0
        xn1 = x1 + dt * sv1
        xn2 = x2 + dt * sv2
        x[3 * p] = xn0
        x[3 * p + 1] = xn1
        x[3 * p + 2] = xn2
        inside = ((home[0] < xn0) & (xn0 < home[3]) & (home[1] < xn1) & (xn1 < home[4])
                  & (home[2] < xn2) & (xn2 < home[5]))
        away += 1 - int(inside)
        s = u0 * u0 + u1 * u1 + u2 * u2
        if not np.isfinite(s):
            if bad < 0:
                bad = p
        elif s > vmax:
            vmax = s
            imax = p
    return bad, np.sqrt(vmax), imax, -1, away


# ---------------------------------------------------------------- per-shape wrappers
# (as in petscmpm.fused: the 1D kernel a compile-time constant of a module-level kernel)
@nb.njit(cache=True)
def p2g_linear(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
               stress, body, gravity, out):
    return p2g_3d(linear_1d, 2, False, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_linear(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
               stress0, home):
    return g2p_3d(linear_1d, 2, False, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_ugimp(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
              stress, body, gravity, out):
    return p2g_3d(gimp_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_ugimp(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
              stress0, home):
    return g2p_3d(gimp_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_bspline2(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
                 stress, body, gravity, out):
    return p2g_3d(bspline2_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_bspline2(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
                 stress0, home):
    return g2p_3d(bspline2_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_bspline3(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
                 stress, body, gravity, out):
    return p2g_3d(bspline3_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_bspline3(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
                 stress0, home):
    return g2p_3d(bspline3_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


def kernels(shape_name):
    """The 3D (P2G, G2P) pair of a tensor-product shape, or None."""
    if shape_name not in ("linear", "ugimp", "bspline2", "bspline3"):
        return None
    return globals()[f"p2g_{shape_name}"], globals()[f"g2p_{shape_name}"]
