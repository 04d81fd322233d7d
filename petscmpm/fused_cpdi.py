"""Fused explicit kernels of CPDI1 (2D): the corner weights evaluated inside P2G and G2P.

The cached path (``shapes.cpdi.cpdi1_evaluate`` into ``residual.ShapeCache``) writes 16
(corner, node) entries a particle — node id, weight and gradient, 64 numbers — that P2G
and G2P then stream.  Here the shape's parameter pass (``CPDI1Shape.param``) forms the
current half vectors r_k = F r_k^0 once a step (4 numbers a particle, with the reach
check), and both kernels evaluate the corners' linear hats from them on the way
(Sadeghirad, Brannon & Burghardt 2011; seed eq. 28-31, the module doc of shapes/cpdi.py):
    S_ip = 1/4 sum_c N_i(x_c),   grad S_ip = a [N_i(x_1) - N_i(x_3)] + b [N_i(x_2) - N_i(x_4)],
    a = (r1y - r2y, r2x - r1x)/V,  b = (r1y + r2y, -r1x - r2x)/V,  V = 4 |r1 x r2|.
P2G: a domain whose corners lie in at most 2 x 2 cells (any domain up to a cell wide) forms
S, N_1 - N_3 and N_2 - N_4 on its 3 x 3 nodes in registers and scatters 9 nodes, with
f_int = -V sigma grad S = (-V sigma a)(N_1 - N_3) + (-V sigma b)(N_2 - N_4); a wider one
scatters each corner's 4 nodes.  G2P needs no merge: the sums over nodes are sums over the
corners of the grid fields interpolated there, v(x_c) = sum_i N_i(x_c) v_i,
    S v = 1/4 sum_c v(x_c),   L = sum_i v_i (x) grad S_ip = [v(x_1) - v(x_3)] (x) a
                                                            + [v(x_2) - v(x_4)] (x) b,
16 node reads, the same for every domain.  The same sums as the cache in another order:
round-off from it (tests/test_fused.py).  USL without an affine momentum part and without
APIC's B_p: those runs keep the cache.  Arrays are flat as in ``petscmpm.fused``; ``param``
is the (n, 4) half-vector array.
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
    from its own cell (outside the ghost layer), or -1.  x, F, R0 flat.  A domain with
    |r1| + |r2| < reach h in both directions passes without its corners' cells: two
    coordinates less than ``reach`` apart lie in cells at most ``reach`` apart (clamping
    only brings them closer)."""
    n = out.shape[0]
    bad = -1
    inv_h = 1.0 / h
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
        if bad >= 0 or ((abs(r1x) + abs(r2x)) * inv_h < reach
                        and (abs(r1y) + abs(r2y)) * inv_h < reach):
            continue
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        pcx, _ = _cell(x0, lo0, inv_h, nc0)
        pcy, _ = _cell(x1, lo1, inv_h, nc1)
        for c in range(4):
            s1 = 1.0 if (c == 1 or c == 2) else -1.0  # corners x -/+ r1 -/+ r2 (shapes/cpdi)
            s2 = 1.0 if c >= 2 else -1.0
            bxc, _ = _cell(x0 + s1 * r1x + s2 * r2x, lo0, inv_h, nc0)
            byc, _ = _cell(x1 + s1 * r1y + s2 * r2y, lo1, inv_h, nc1)
            if abs(bxc - pcx) > reach or abs(byc - pcy) > reach:
                bad = p
                break
    return bad


@nb.njit(inline="always")
def _corner(c, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h, nc0, nc1):
    """Corner c of the domain (x -/+ r1 -/+ r2, shapes/cpdi): its cell (clamped) and local
    coordinates (scalars: no arrays in an inlined helper, petscmpm.fused)."""
    s1 = 1.0 if (c == 1 or c == 2) else -1.0
    s2 = 1.0 if c >= 2 else -1.0
    bxc, xi = _cell(x0 + s1 * r1x + s2 * r2x, lo0, inv_h, nc0)
    byc, eta = _cell(x1 + s1 * r1y + s2 * r2y, lo1, inv_h, nc1)
    return bxc, byc, xi, eta


@nb.njit(inline="always")
def _gradient_coefficients(r1x, r1y, r2x, r2y):
    """a and b of the module doc, V = 4 |r1 x r2|."""
    iV = 1.0 / (4.0 * abs(r1x * r2y - r1y * r2x))
    return (r1y - r2y) * iV, (r2x - r1x) * iV, (r1y + r2y) * iV, (-r1x - r2x) * iV


@nb.njit(inline="always")
def _window(b, w0, f):
    """A corner's 1D hats (1 - f, f) on its cell b placed in the 3-node window from node w0
    (b - w0 is 0 or 1) without a branch; exact: each sum has a product 0 * f."""
    s = float(b - w0)
    return (1.0 - s) * (1.0 - f), (1.0 - s) * f + s * (1.0 - f), s * f


@nb.njit(inline="always")
def _scatter(out, k, N, qm, qv0, qv1, f0, f1):
    """One corner-node entry of a stretched domain: N (m/4, m v/4, -V sigma g_c)."""
    out[k] += N * qm
    out[k + 1] += N * qv0
    out[k + 2] += N * qv1
    out[k + 3] += N * f0
    out[k + 4] += N * f1


@nb.njit(cache=True)
def p2g_cpdi1(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
              stress, body, gravity, out):
    """fused.p2g_2d's P2G of [m, m v, f_int, f_ext] (7 values a node, flat) with the CPDI1
    weights from the half vectors ``param`` (module doc: 9 merged nodes, or 16 entries for
    a domain over more than 2 x 2 cells); no affine part.  Returns the first stray
    particle or -1 and the largest det F_p (at least 1)."""
    if affine is not None:
        raise ValueError("fused_cpdi.p2g_cpdi1: an affine momentum part takes the cache")
    n = mass.shape[0]
    nloc = out.shape[0] // 7
    inv_h = 1.0 / h
    lo0 = lo[0]  # in locals: a store to the grid array could alias them otherwise
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    gs0 = gstart[0]
    gs1 = gstart[1]
    gx = gsize[0]
    d = 7 * gx
    has_body = body.shape[0] == 2 * n
    jmax = 1.0
    for p in range(n):
        r1x = param[p, 0]
        r1y = param[p, 1]
        r2x = param[p, 2]
        r2y = param[p, 3]
        mp, v0, v1, s00, s01, s10, s11, vol, J = particle_loads(p, mass, v, stress, vol0, F)
        jmax = max(jmax, J)  # the largest dilation (the explicit steppers' wave speed)
        b0 = gravity[0] + (body[2 * p] if has_body else 0.0)  # g + b
        b1 = gravity[1] + (body[2 * p + 1] if has_body else 0.0)
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        ax, ay, bx, by = _gradient_coefficients(r1x, r1y, r2x, r2y)
        qm = 0.25 * mp
        qv0 = qm * v0
        qv1 = qm * v1
        fa0 = -vol * (s00 * ax + s01 * ay)  # -V sigma a, -V sigma b (module doc)
        fa1 = -vol * (s10 * ax + s11 * ay)
        fb0 = -vol * (s00 * bx + s01 * by)
        fb1 = -vol * (s10 * bx + s11 * by)
        c0 = _corner(0, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h, nc0, nc1)
        c1 = _corner(1, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h, nc0, nc1)
        c2 = _corner(2, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h, nc0, nc1)
        c3 = _corner(3, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h, nc0, nc1)
        mnx = min(min(c0[0], c1[0]), min(c2[0], c3[0]))
        mny = min(min(c0[1], c1[1]), min(c2[1], c3[1]))
        if (max(max(c0[0], c1[0]), max(c2[0], c3[0])) - mnx <= 1
                and max(max(c0[1], c1[1]), max(c2[1], c3[1])) - mny <= 1):
            # the 3 x 3 window from the lowest corner cell (moved inwards at the grid's end)
            wx0 = min(mnx, nc0 - 2)
            wy0 = min(mny, nc1 - 2)
            X0 = _window(c0[0], wx0, c0[2])
            Y0 = _window(c0[1], wy0, c0[3])
            X1 = _window(c1[0], wx0, c1[2])
            Y1 = _window(c1[1], wy0, c1[3])
            X2 = _window(c2[0], wx0, c2[2])
            Y2 = _window(c2[1], wy0, c2[3])
            X3 = _window(c3[0], wx0, c3[2])
            Y3 = _window(c3[1], wy0, c3[3])
            node0 = (wx0 - gs0) + (wy0 - gs1) * gx
            if node0 < 0 or node0 + 2 + 2 * gx >= nloc:
                return p, jmax
            for jb in range(3):
                for ia in range(3):
                    n0 = X0[ia] * Y0[jb]  # N_i(x_c), the corners in order
                    n1 = X1[ia] * Y1[jb]
                    n2 = X2[ia] * Y2[jb]
                    n3 = X3[ia] * Y3[jb]
                    S = (n0 + n1) + (n2 + n3)  # 4 S_ip
                    D13 = n0 - n2
                    D24 = n1 - n3
                    k = 7 * (node0 + ia) + d * jb
                    out[k] += S * qm
                    out[k + 1] += S * qv0
                    out[k + 2] += S * qv1
                    out[k + 3] += fa0 * D13 + fb0 * D24  # f_int = -V sigma . grad S
                    out[k + 4] += fa1 * D13 + fb1 * D24
                    if has_body:  # else f_ext = m_i g on the grid (transfer.p2g)
                        out[k + 5] += S * qm * b0
                        out[k + 6] += S * qm * b1
            continue
        for cc in range(4):  # a stretched domain: each corner's 4 nodes
            bxc, byc, xi, eta = _corner(cc, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h,
                                        nc0, nc1)
            sg = 1.0 if cc < 2 else -1.0  # g_c = a, b, -a, -b
            f0 = sg * (fa0 if cc % 2 == 0 else fb0)
            f1 = sg * (fa1 if cc % 2 == 0 else fb1)
            node0 = (bxc - gs0) + (byc - gs1) * gx
            if node0 < 0 or node0 + 1 + gx >= nloc:
                return p, jmax
            k = 7 * node0
            _scatter(out, k, (1.0 - xi) * (1.0 - eta), qm, qv0, qv1, f0, f1)
            _scatter(out, k + 7, xi * (1.0 - eta), qm, qv0, qv1, f0, f1)
            _scatter(out, k + d, (1.0 - xi) * eta, qm, qv0, qv1, f0, f1)
            _scatter(out, k + d + 7, xi * eta, qm, qv0, qv1, f0, f1)
            if has_body:
                for m in range(4):
                    N = ((1.0 - xi) if m % 2 == 0 else xi) * ((1.0 - eta) if m < 2 else eta)
                    kk = k + 7 * (m % 2) + d * (m // 2)
                    out[kk + 5] += N * qm * b0
                    out[kk + 6] += N * qm * b1
    return -1, jmax


@nb.njit(inline="always")
def _corner_fields(grid, c, gw, d, gs0, gs1, gx):
    """v and a interpolated at a corner by the linear hats of its cell (4 nodes)."""
    bxc, byc, xi, eta = c
    k = gw * ((bxc - gs0) + (byc - gs1) * gx)
    n00 = (1.0 - xi) * (1.0 - eta)
    n10 = xi * (1.0 - eta)
    n01 = (1.0 - xi) * eta
    n11 = xi * eta
    k1 = k + gw
    k2 = k + d
    k3 = k2 + gw
    return (n00 * grid[k] + n10 * grid[k1] + n01 * grid[k2] + n11 * grid[k3],
            n00 * grid[k + 1] + n10 * grid[k1 + 1] + n01 * grid[k2 + 1] + n11 * grid[k3 + 1],
            n00 * grid[k + 2] + n10 * grid[k1 + 2] + n01 * grid[k2 + 2] + n11 * grid[k3 + 2],
            n00 * grid[k + 3] + n10 * grid[k1 + 3] + n01 * grid[k2 + 3] + n11 * grid[k3 + 3])


@nb.njit(cache=True)
def g2p_cpdi1(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
              stress0, home):
    """fused.g2p_2d with the CPDI1 weights, from the grid fields at the four corners
    (module doc): the FLIP/PIC blend, L_p and the speed check in one pass (no B_p, no
    material: those runs keep the cache).  Returns (first non-finite particle or -1,
    max |v_p|, its particle, -1, the new positions outside ``home``: fused.particle_update)."""
    if B is not None or elastic is not None:
        raise ValueError("fused_cpdi.g2p_cpdi1: APIC or an in-pass material takes the cache")
    n = x.shape[0] // 2
    inv_h = 1.0 / h
    lo0 = lo[0]
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    gs0 = gstart[0]
    gs1 = gstart[1]
    gx = gsize[0]
    d = gw * gx
    bad = -1
    bad_stress = -1
    vmax = 0.0
    imax = 0
    away = 0
    for p in range(n):
        r1x = param[p, 0]
        r1y = param[p, 1]
        r2x = param[p, 2]
        r2y = param[p, 3]
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        ax, ay, bx, by = _gradient_coefficients(r1x, r1y, r2x, r2y)
        e0 = _corner_fields(grid, _corner(0, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h,
                                          nc0, nc1), gw, d, gs0, gs1, gx)
        e1 = _corner_fields(grid, _corner(1, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h,
                                          nc0, nc1), gw, d, gs0, gs1, gx)
        e2 = _corner_fields(grid, _corner(2, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h,
                                          nc0, nc1), gw, d, gs0, gs1, gx)
        e3 = _corner_fields(grid, _corner(3, x0, x1, r1x, r1y, r2x, r2y, lo0, lo1, inv_h,
                                          nc0, nc1), gw, d, gs0, gs1, gx)
        sv0 = 0.25 * (e0[0] + e1[0] + e2[0] + e3[0])  # S v = 1/4 sum_c v(x_c)
        sv1 = 0.25 * (e0[1] + e1[1] + e2[1] + e3[1])
        sa0 = 0.25 * (e0[2] + e1[2] + e2[2] + e3[2])
        sa1 = 0.25 * (e0[3] + e1[3] + e2[3] + e3[3])
        d0 = e0[0] - e2[0]  # L = (v(x_1) - v(x_3)) (x) a + (v(x_2) - v(x_4)) (x) b
        d1 = e0[1] - e2[1]
        f0 = e1[0] - e3[0]
        f1 = e1[1] - e3[1]
        bad, vmax, imax, bad_stress, away = particle_update(
            p, x0, x1, sv0, sa0, sv1, sa1, d0 * ax + f0 * bx, d0 * ay + f0 * by,
            d1 * ax + f1 * bx, d1 * ay + f1 * by, dt, flip, x, v, L, elastic, stress0, home,
            bad, vmax, imax, bad_stress, away)
    return bad, np.sqrt(vmax), imax, bad_stress, away
