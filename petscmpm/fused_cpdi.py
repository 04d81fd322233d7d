"""Fused explicit kernels of CPDI1 (2D): the corner weights evaluated inside P2G and G2P.

The cached path (``shapes.cpdi.cpdi1_evaluate`` into ``residual.ShapeCache``) writes 16
(corner, node) entries a particle — node id, weight and gradient, 64 numbers — that P2G
and G2P then stream.  Here the shape's parameter pass (``CPDI1Shape.param``) forms the
current half vectors r_k = F r_k^0 once a step (4 numbers a particle, with the reach
check), and both kernels evaluate the corners' linear hats from them on the way
(Sadeghirad, Brannon & Burghardt 2011; seed eq. 28-31, the module doc of shapes/cpdi.py):
    S_ip = 1/4 sum_c N_i(x_c),   grad S_ip = sum_c N_i(x_c) g_c,
    g_1 = a, g_2 = b, g_3 = -a, g_4 = -b,  a = (r1y - r2y, r2x - r1x)/V,
    b = (r1y + r2y, -r1x - r2x)/V,  V = 4 |r1 x r2|.
A domain whose corners lie in at most 2 x 2 cells sums its 16 corner-node entries on its
3 x 3 nodes before the scatter (gather); a wider one adds the 16 entries in the cached
path's order.  The same sums as the cache in another order: 1.4-2.5e-14 from it
(tests/test_fused.py).  USL without an affine momentum part and without APIC's B_p: those
runs keep the cache.  Arrays are flat as in ``petscmpm.fused``; ``param`` is the (n, 4)
half-vector array.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm.fused import particle_loads, particle_update
from petscmpm.shapes.cpdi import _cell


@nb.njit(cache=True)
def half_vectors(x, F, R0, lo, h, ncell, reach, out):
    """out[p] = (r1x, r1y, r2x, r2y), r_k = F_p r_k^0 (R0 row-major, r1 = column 0, as in
    cpdi1_evaluate); returns the first particle with a corner more than ``reach`` cells
    from its own cell (outside the ghost layer), or -1.  x, F, R0 flat."""
    n = out.shape[0]
    bad = -1
    lo0 = lo[0]
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    for p in range(n):
        q = 4 * p
        r1x = F[q] * R0[q] + F[q + 1] * R0[q + 2]
        r1y = F[q + 2] * R0[q] + F[q + 3] * R0[q + 2]
        r2x = F[q] * R0[q + 1] + F[q + 1] * R0[q + 3]
        r2y = F[q + 2] * R0[q + 1] + F[q + 3] * R0[q + 3]
        out[p, 0] = r1x
        out[p, 1] = r1y
        out[p, 2] = r2x
        out[p, 3] = r2y
        if bad >= 0:
            continue
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        pcx, _ = _cell(x0, lo0, h, nc0)
        pcy, _ = _cell(x1, lo1, h, nc1)
        for c in range(4):
            s1 = 1.0 if (c == 1 or c == 2) else -1.0  # corners x -/+ r1 -/+ r2 (shapes/cpdi)
            s2 = 1.0 if c >= 2 else -1.0
            bxc, _ = _cell(x0 + s1 * r1x + s2 * r2x, lo0, h, nc0)
            byc, _ = _cell(x1 + s1 * r1y + s2 * r2y, lo1, h, nc1)
            if abs(bxc - pcx) > reach or abs(byc - pcy) > reach:
                bad = p
                break
    return bad


@nb.njit(inline="always")
def _corner(c, x0, x1, r1x, r1y, r2x, r2y, ax, ay, bx, by, lo0, lo1, h, nc0, nc1):
    """Corner c of the domain (x -/+ r1 -/+ r2, shapes/cpdi): its cell (clamped), local
    coordinates and gradient coefficient g_c = a, b, -a, -b (scalars: no arrays in an
    inlined helper, petscmpm.fused)."""
    s1 = 1.0 if (c == 1 or c == 2) else -1.0
    s2 = 1.0 if c >= 2 else -1.0
    sg = 1.0 if c < 2 else -1.0
    cgx = sg * (ax if c % 2 == 0 else bx)
    cgy = sg * (ay if c % 2 == 0 else by)
    bxc, xi = _cell(x0 + s1 * r1x + s2 * r2x, lo0, h, nc0)
    byc, eta = _cell(x1 + s1 * r1y + s2 * r2y, lo1, h, nc1)
    return bxc, byc, xi, eta, cgx, cgy


@nb.njit(inline="always")
def _gradient_coefficients(r1x, r1y, r2x, r2y):
    """a and b of the module doc, V = 4 |r1 x r2|."""
    V = 4.0 * abs(r1x * r2y - r1y * r2x)
    return (r1y - r2y) / V, (r2x - r1x) / V, (r1y + r2y) / V, (-r1x - r2x) / V


@nb.njit(cache=True)
def p2g_cpdi1(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
              stress, body, gravity, out):
    """fused.p2g_2d's P2G of [m, m v, f_int, f_ext] (7 values a node, flat) with the CPDI1
    weights from the half vectors ``param``; no affine part.  A domain whose corners lie
    in at most 2 x 2 cells (any domain up to a cell wide) sums its 16 corner-node entries
    onto the 3 x 3 nodes first and scatters 9 nodes (the cached path adds the 16 entries:
    the same sums in another order, round-off); a wider one scatters the 16.  Returns the
    first stray particle or -1 and the largest det F_p (at least 1)."""
    if affine is not None:
        raise ValueError("fused_cpdi.p2g_cpdi1: an affine momentum part takes the cache")
    n = mass.shape[0]
    nloc = out.shape[0] // 7
    lo0 = lo[0]  # in locals: a store to the grid array could alias them otherwise
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    gs0 = gstart[0]
    gs1 = gstart[1]
    gx = gsize[0]
    has_body = body.shape[0] == 2 * n
    cb = np.empty((4, 2), dtype=np.int64)  # the corners' cells, coordinates, g_c
    cf = np.empty((4, 4))
    W = np.empty(9)  # merged weights and gradients on the 3 x 3 nodes
    G0 = np.empty(9)
    G1 = np.empty(9)
    jmax = 1.0
    for p in range(n):
        r1x = param[p, 0]
        r1y = param[p, 1]
        r2x = param[p, 2]
        r2y = param[p, 3]
        ax, ay, bx, by = _gradient_coefficients(r1x, r1y, r2x, r2y)
        mp, v0, v1, s00, s01, s10, s11, vol, J = particle_loads(p, mass, v, stress, vol0, F)
        jmax = max(jmax, J)  # the largest dilation (the explicit steppers' wave speed)
        b0 = gravity[0] + (body[2 * p] if has_body else 0.0)  # g + b
        b1 = gravity[1] + (body[2 * p + 1] if has_body else 0.0)
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        mnx = mny = nc0 + nc1
        mxx = mxy = -1
        for c in range(4):
            bxc, byc, xi, eta, cgx, cgy = _corner(c, x0, x1, r1x, r1y, r2x, r2y, ax, ay,
                                                  bx, by, lo0, lo1, h, nc0, nc1)
            cb[c, 0] = bxc
            cb[c, 1] = byc
            cf[c, 0] = xi
            cf[c, 1] = eta
            cf[c, 2] = cgx
            cf[c, 3] = cgy
            mnx = min(mnx, bxc)
            mxx = max(mxx, bxc)
            mny = min(mny, byc)
            mxy = max(mxy, byc)
        if mxx - mnx <= 1 and mxy - mny <= 1:
            # the 3 x 3 window from the lowest corner cell (moved inwards at the grid's end)
            wx0 = min(mnx, nc0 - 2)
            wy0 = min(mny, nc1 - 2)
            for j in range(9):
                W[j] = 0.0
                G0[j] = 0.0
                G1[j] = 0.0
            for c in range(4):
                xi, eta, cgx, cgy = cf[c, 0], cf[c, 1], cf[c, 2], cf[c, 3]
                o = (cb[c, 0] - wx0) + 3 * (cb[c, 1] - wy0)
                for jb in range(2):
                    ny = (1.0 - eta) if jb == 0 else eta
                    for ia in range(2):
                        N = ((1.0 - xi) if ia == 0 else xi) * ny
                        j = o + ia + 3 * jb
                        W[j] += 0.25 * N  # S_ip = 1/4 sum_c N_i(x_c)
                        G0[j] += N * cgx  # grad S_ip = sum_c N_i(x_c) g_c
                        G1[j] += N * cgy
            node0 = (wx0 - gs0) + (wy0 - gs1) * gx
            if node0 < 0 or node0 + 2 + 2 * gx >= nloc:
                return p, jmax
            for jb in range(3):
                for ia in range(3):
                    j = ia + 3 * jb
                    k = 7 * (node0 + ia + jb * gx)
                    wgt = W[j]
                    g0 = G0[j]
                    g1 = G1[j]
                    out[k] += wgt * mp
                    out[k + 1] += wgt * mp * v0
                    out[k + 2] += wgt * mp * v1
                    out[k + 3] -= vol * (s00 * g0 + s01 * g1)  # f_int = -V sigma . grad S
                    out[k + 4] -= vol * (s10 * g0 + s11 * g1)
                    if has_body:  # else f_ext = m_i g on the grid (transfer.p2g)
                        out[k + 5] += wgt * mp * b0
                        out[k + 6] += wgt * mp * b1
            continue
        for c in range(4):  # a stretched domain: the 16 entries
            xi, eta, cgx, cgy = cf[c, 0], cf[c, 1], cf[c, 2], cf[c, 3]
            node0 = (cb[c, 0] - gs0) + (cb[c, 1] - gs1) * gx
            if node0 < 0 or node0 + 1 + gx >= nloc:
                return p, jmax
            for jb in range(2):
                ny = (1.0 - eta) if jb == 0 else eta
                for ia in range(2):
                    N = ((1.0 - xi) if ia == 0 else xi) * ny
                    wgt = 0.25 * N
                    g0 = N * cgx
                    g1 = N * cgy
                    k = 7 * (node0 + ia + jb * gx)
                    out[k] += wgt * mp
                    out[k + 1] += wgt * mp * v0
                    out[k + 2] += wgt * mp * v1
                    out[k + 3] -= vol * (s00 * g0 + s01 * g1)
                    out[k + 4] -= vol * (s10 * g0 + s11 * g1)
                    if has_body:
                        out[k + 5] += wgt * mp * b0
                        out[k + 6] += wgt * mp * b1
    return -1, jmax


@nb.njit(cache=True)
def g2p_cpdi1(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
              stress0):
    """fused.g2p_2d with the CPDI1 weights (merged on 3 x 3 nodes as in p2g_cpdi1): the
    FLIP/PIC blend, L_p = sum_i v_i (x) grad S_ip and the speed check in one pass (no B_p,
    no material: those runs keep the cache).  Returns (first non-finite particle or -1,
    max |v_p|, its particle, -1)."""
    if B is not None or elastic is not None:
        raise ValueError("fused_cpdi.g2p_cpdi1: APIC or an in-pass material takes the cache")
    n = x.shape[0] // 2
    lo0 = lo[0]
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    gs0 = gstart[0]
    gs1 = gstart[1]
    gx = gsize[0]
    cb = np.empty((4, 2), dtype=np.int64)
    cf = np.empty((4, 4))
    W = np.empty(9)
    G0 = np.empty(9)
    G1 = np.empty(9)
    bad = -1
    bad_stress = -1
    vmax = 0.0
    imax = 0
    for p in range(n):
        r1x = param[p, 0]
        r1y = param[p, 1]
        r2x = param[p, 2]
        r2y = param[p, 3]
        ax, ay, bx, by = _gradient_coefficients(r1x, r1y, r2x, r2y)
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        mnx = mny = nc0 + nc1
        mxx = mxy = -1
        for c in range(4):
            bxc, byc, xi, eta, cgx, cgy = _corner(c, x0, x1, r1x, r1y, r2x, r2y, ax, ay,
                                                  bx, by, lo0, lo1, h, nc0, nc1)
            cb[c, 0] = bxc
            cb[c, 1] = byc
            cf[c, 0] = xi
            cf[c, 1] = eta
            cf[c, 2] = cgx
            cf[c, 3] = cgy
            mnx = min(mnx, bxc)
            mxx = max(mxx, bxc)
            mny = min(mny, byc)
            mxy = max(mxy, byc)
        sv0 = sv1 = sa0 = sa1 = 0.0
        l00 = l01 = l10 = l11 = 0.0
        if mxx - mnx <= 1 and mxy - mny <= 1:
            wx0 = min(mnx, nc0 - 2)
            wy0 = min(mny, nc1 - 2)
            for j in range(9):
                W[j] = 0.0
                G0[j] = 0.0
                G1[j] = 0.0
            for c in range(4):
                xi, eta, cgx, cgy = cf[c, 0], cf[c, 1], cf[c, 2], cf[c, 3]
                o = (cb[c, 0] - wx0) + 3 * (cb[c, 1] - wy0)
                for jb in range(2):
                    ny = (1.0 - eta) if jb == 0 else eta
                    for ia in range(2):
                        N = ((1.0 - xi) if ia == 0 else xi) * ny
                        j = o + ia + 3 * jb
                        W[j] += 0.25 * N
                        G0[j] += N * cgx
                        G1[j] += N * cgy
            node0 = (wx0 - gs0) + (wy0 - gs1) * gx
            for jb in range(3):
                for ia in range(3):
                    j = ia + 3 * jb
                    k = gw * (node0 + ia + jb * gx)
                    wgt = W[j]
                    g0 = G0[j]
                    g1 = G1[j]
                    u0 = grid[k]
                    u1 = grid[k + 1]
                    sv0 += wgt * u0
                    sa0 += wgt * grid[k + 2]
                    sv1 += wgt * u1
                    sa1 += wgt * grid[k + 3]
                    l00 += u0 * g0
                    l01 += u0 * g1
                    l10 += u1 * g0
                    l11 += u1 * g1
        else:
            for c in range(4):
                xi, eta, cgx, cgy = cf[c, 0], cf[c, 1], cf[c, 2], cf[c, 3]
                node0 = (cb[c, 0] - gs0) + (cb[c, 1] - gs1) * gx
                for jb in range(2):
                    ny = (1.0 - eta) if jb == 0 else eta
                    for ia in range(2):
                        N = ((1.0 - xi) if ia == 0 else xi) * ny
                        wgt = 0.25 * N
                        g0 = N * cgx
                        g1 = N * cgy
                        k = gw * (node0 + ia + jb * gx)
                        u0 = grid[k]
                        u1 = grid[k + 1]
                        sv0 += wgt * u0
                        sa0 += wgt * grid[k + 2]
                        sv1 += wgt * u1
                        sa1 += wgt * grid[k + 3]
                        l00 += u0 * g0
                        l01 += u0 * g1
                        l10 += u1 * g0
                        l11 += u1 * g1
        bad, vmax, imax, bad_stress = particle_update(
            p, x0, x1, sv0, sa0, sv1, sa1, l00, l01, l10, l11, dt, flip, x, v, L, elastic,
            stress0, bad, vmax, imax, bad_stress)
    return bad, np.sqrt(vmax), imax, bad_stress
