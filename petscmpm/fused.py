"""Fused explicit kernels: the shape functions evaluated inside P2G and G2P (2D).

The general path (``residual.ShapeCache``) writes every particle's node ids, weights and
gradients to a per-step cache that P2G and G2P then stream: 16 (linear) to 48 (cpGIMP)
numbers per particle written once and read twice.  For the tensor-product shapes (linear,
uGIMP, cpGIMP, quadratic and cubic B-splines) the weights are cheaper to recompute from
x_p than to store, so these kernels evaluate the same 1D kernels (``shapes/*``) per
particle into a few L1-resident numbers and scatter or gather straight away; the results
are those of ``transfer.p2g`` and ``transfer.g2p_blend`` / ``apic_b`` (same operations in
the same order, bit-identical, except APIC's D_p = sum_i w_ip r r^T, summed direction by
direction here: equal to round-off; tests/test_fused.py).  The kernels are written for
dim = 2 (3D: petscmpm.fused3d): with the dimension a run-time value numba cannot unroll
the component loops, and the generic kernel measured 1.5x slower (docs/performance.md).

A per-shape wrapper binds the 1D kernel as a compile-time constant (numba caches a
module-level kernel once; a function passed as an argument would not be cached).

Every per-particle and per-node array is passed flat (``a.reshape(-1)``, row p at
a[width * p:]): the row width is then a compile-time constant instead of a run-time stride
(one register per array, and a G2P that also updates the material touches nine).  The
helpers are written so that numba's reference counting stays out of the particle loops
(an inlined helper that takes arrays and branches leaves an NRT call pair a particle:
``particle_loads``, ``_weights``; docs/performance.md, session 14).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm.materials.base import row
from petscmpm.shapes.bspline import bspline2_1d, bspline3_1d
from petscmpm.shapes.cpgimp import cpgimp_1d
from petscmpm.shapes.gimp import gimp_1d
from petscmpm.shapes.linear import linear_1d
from petscmpm.shapes.tensor import reflect
from petscmpm.transfer import AFFINE_APIC, AFFINE_APIC_GRADIENT, AFFINE_GIVEN, AFFINE_NONE


def flat(a):
    """The flat view of a C-contiguous array, as these kernels take them (reshape would
    copy any other silently, and the kernels' writes would be lost)."""
    if not a.flags.c_contiguous:
        raise ValueError("petscmpm.fused: a kernel array is not C-contiguous")
    return a.reshape(-1)


@nb.njit(inline="always")
def _weights(w1d, npd, fold, x0, x1, lo0, lo1, inv_h, nc0, nc1, p0, p1, wx, dwx, wy, dwy):
    """1D weights and derivatives of the particle at (x0, x1) with shape parameters (p0,
    p1) in both directions into wx, dwx, wy, dwy (tensor.tensor_evaluate's first half);
    returns the base nodes and whether the whole stencil lies on the grid.  Scalars in,
    and four arrays rather than rows of one: an inlined helper that takes arrays and
    branches leaves numba's reference counting of them in the particle loop (NRT calls,
    every live value spilled around them: uGIMP's P2G 1.3x slower, docs/performance.md)."""
    bx = w1d((x0 - lo0) * inv_h, nc0, p0, wx, dwx)
    by = w1d((x1 - lo1) * inv_h, nc1, p1, wy, dwy)
    if fold:
        reflect(bx, nc0, wx, dwx)
        reflect(by, nc1, wy, dwy)
    inside = bx >= 0 and by >= 0 and bx + npd - 1 <= nc0 and by + npd - 1 <= nc1
    return bx, by, inside


@nb.njit(inline="always")
def particle_loads(p, mass, v, stress, vol0, F):
    """What a 2D P2G reads of particle p, into locals (a store to the grid array could
    alias them otherwise): m, v, sigma, V = det F V^0 and det F (flat arrays).  Branch-free: a
    branch in an inlined helper that takes arrays leaves numba's reference counting of
    them in the loop (an NRT_incref/decref call pair a particle, and every live value
    spilled around it: the linear P2G 2x slower, docs/performance.md)."""
    q = 4 * p
    J = F[q] * F[q + 3] - F[q + 1] * F[q + 2]
    vol = vol0[p] * J  # V_p = det F_p V_p^0
    return (mass[p], v[2 * p], v[2 * p + 1], stress[q], stress[q + 1], stress[q + 2],
            stress[q + 3], vol, J)


@nb.njit(inline="always")
def p2g_2d(w1d, npd, fold, x, lo, h, ncell, gstart, gsize, param, mass, v, affine,
           affine_kind, vol0, F, stress, body, gravity, out):
    """transfer.p2g (both blocks, one vector: the velocity) with the weights of the 1D
    kernel ``w1d`` evaluated on the way; ``affine`` None (no affine momentum part) or the
    particles' B_p, C_p or L_p of ``affine_kind``; ``out`` the nodes' [m, m v, f_int,
    f_ext].  Every per-particle and per-node array is flat (module docstring).  Returns
    the first stray particle or -1, and the largest det F_p (at least 1)."""
    n = mass.shape[0]
    nloc = out.shape[0] // 7
    inv_h = 1.0 / h
    lo0 = lo[0]  # in locals: a store to the grid array could alias them otherwise
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    shared = param.shape[0] != n or n == 1
    has_body = body.shape[0] == 2 * n
    wx = np.empty(npd)
    dwx = np.empty(npd)
    wy = np.empty(npd)
    dwy = np.empty(npd)
    gx = gsize[0]
    span = (npd - 1) * (1 + gx)  # last node of the stencil relative to its first
    jmax = 1.0
    for p in range(n):
        r = 0 if shared else p
        bx, by, inside = _weights(w1d, npd, fold, x[2 * p], x[2 * p + 1], lo0, lo1, inv_h,
                                  nc0, nc1, param[r, 0], param[r, 1], wx, dwx, wy, dwy)
        node0 = (bx - gstart[0]) + (by - gstart[1]) * gx
        if inside and (node0 < 0 or node0 + span >= nloc):
            return p, jmax
        mp, v0, v1, s00, s01, s10, s11, vol, J = particle_loads(p, mass, v, stress, vol0, F)
        jmax = max(jmax, J)  # the largest dilation (the explicit steppers' wave speed)
        b0 = gravity[0] + (body[2 * p] if has_body else 0.0)  # g + b
        b1 = gravity[1] + (body[2 * p + 1] if has_body else 0.0)
        c00 = c01 = c10 = c11 = 0.0
        a00 = a01 = a10 = a11 = 0.0
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        if affine is not None:
            a00, a01, a10, a11 = affine[4 * p], affine[4 * p + 1], affine[4 * p + 2], \
                affine[4 * p + 3]
        if affine is None:  # pruned at compile time (no affine part)
            pass
        elif affine_kind == AFFINE_GIVEN:
            c00, c01, c10, c11 = a00, a01, a10, a11
        elif affine_kind == AFFINE_APIC:
            # C = B D^-1, D = sum_i w_ip r r^T (transfer.apic_c), by direction: with
            # w_ab = wx_a wy_b and r = (r0_a, r1_b), D_00 = sum wx r0^2 sum wy, D_01 =
            # sum wx r0 sum wy r1, D_11 = sum wx sum wy r1^2 (2 npd terms instead of
            # npd^2; the same sums to round-off)
            sx0 = sx1 = sx2 = sy0 = sy1 = sy2 = 0.0
            for a in range(npd):
                if inside or 0 <= bx + a <= nc0:  # off the grid: zero weight
                    r0 = lo0 + h * (bx + a) - x0
                    sx0 += wx[a]
                    sx1 += wx[a] * r0
                    sx2 += wx[a] * r0 * r0
            for b in range(npd):
                if inside or 0 <= by + b <= nc1:
                    r1 = lo1 + h * (by + b) - x1
                    sy0 += wy[b]
                    sy1 += wy[b] * r1
                    sy2 += wy[b] * r1 * r1
            d00 = sx2 * sy0
            d01 = d10 = sx1 * sy1
            d11 = sx0 * sy2
            det_d = d00 * d11 - d01 * d10
            i00 = d11 / det_d
            i01 = -d01 / det_d
            i11 = d00 / det_d
            c00 = a00 * i00 + a01 * i01
            c01 = a00 * i01 + a01 * i11
            c10 = a10 * i00 + a11 * i01
            c11 = a10 * i01 + a11 * i11
        for b in range(npd):
            wyb = wy[b]
            dy = dwy[b]
            for a in range(npd):
                if not (inside or (0 <= bx + a <= nc0 and 0 <= by + b <= nc1)):
                    continue  # off the grid: the cache pads it with zero weight
                i = node0 + a + b * gx
                if not inside and (i < 0 or i >= nloc):
                    return p, jmax
                wgt = wx[a] * wyb
                g0 = dwx[a] * wyb * inv_h
                g1 = wx[a] * dy * inv_h
                k = 7 * i
                out[k] += wgt * mp
                out[k + 1] += wgt * mp * v0
                out[k + 2] += wgt * mp * v1
                # the affine part of the momentum (a node's sum sees the same additions in
                # the same order as in transfer.p2g)
                if affine is None:
                    pass
                elif affine_kind == AFFINE_APIC_GRADIENT:
                    out[k + 1] += mp * (a00 * g0 + a01 * g1)
                    out[k + 2] += mp * (a10 * g0 + a11 * g1)
                elif affine_kind != AFFINE_NONE:
                    r0 = lo0 + h * (bx + a) - x0
                    r1 = lo1 + h * (by + b) - x1
                    out[k + 1] += wgt * mp * (c00 * r0 + c01 * r1)
                    out[k + 2] += wgt * mp * (c10 * r0 + c11 * r1)
                out[k + 3] -= vol * (s00 * g0 + s01 * g1)  # f_int = -V sigma . grad w
                out[k + 4] -= vol * (s10 * g0 + s11 * g1)
                if has_body:  # else f_ext = m_i g on the grid (transfer.p2g)
                    out[k + 5] += wgt * mp * b0
                    out[k + 6] += wgt * mp * b1
    return -1, jmax


@nb.njit(inline="always")
def particle_update(p, x0, x1, sv0, sa0, sv1, sa1, l00, l01, l10, l11, dt, flip, x, v, L,
                    elastic, stress0, home, bad, vmax, imax, bad_stress, away):
    """The end of a fused G2P for particle p from its interpolated v^{n+1} (sv), a (sa) and
    L: L stored, or the plane-strain linear-elastic update of ``elastic`` (lame, F, strain,
    stress) with L in registers, plus the prestress ``stress0`` (each None or a tuple or
    array, L None then: numba prunes the branch of an argument that is None at compile
    time, not of a tuple's member; a run-time test of the prestress in the loop made the
    linear G2P 1.6x slower on AMD EPYC); the FLIP/PIC blend, the position, the speed
    check, and the count ``away`` of new positions not strictly inside the box ``home`` =
    (lo0, lo1, hi0, hi1) (Particles.home_box: the migration's classification skips its
    pass when none is; NaN counts).  x, v, L and the material's per-particle arrays are
    flat.  Returns the updated (bad, vmax^2, imax, bad_stress, away)."""
    q = 4 * p
    if elastic is not None:
        lame, F, eps, stress = elastic
        # F <- (I + dt L) F (transfer.update_f_row), eps += dt sym(L), sigma = sigma_0 +
        # lambda tr(eps) I + 2 mu eps (materials.linear_elastic, plane strain)
        r = row(lame, p)
        lam = lame[r, 0]
        mu = lame[r, 1]
        _update_f_2d(F, q, dt, l00, l01, l10, l11)
        e00 = eps[q] + 0.5 * dt * (l00 + l00)
        e01 = eps[q + 1] + 0.5 * dt * (l01 + l10)
        e10 = eps[q + 2] + 0.5 * dt * (l10 + l01)
        e11 = eps[q + 3] + 0.5 * dt * (l11 + l11)
        eps[q] = e00
        eps[q + 1] = e01
        eps[q + 2] = e10
        eps[q + 3] = e11
        tr = e00 + e11
        s00 = 2.0 * mu * e00 + lam * tr
        s01 = 2.0 * mu * e01
        s10 = 2.0 * mu * e10
        s11 = 2.0 * mu * e11 + lam * tr
        bad_stress = _store_stress(stress, stress0, p, s00, s01, s10, s11, bad_stress)
    if L is not None:  # (None when a material is updated here)
        L[q] = l00
        L[q + 1] = l01
        L[q + 2] = l10
        L[q + 3] = l11
    # v <- flip (v + dt S a) + (1 - flip) S v^{n+1};  x <- x + dt S v^{n+1} (seed eq. 14)
    u0 = flip * (v[2 * p] + dt * sa0) + (1.0 - flip) * sv0
    u1 = flip * (v[2 * p + 1] + dt * sa1) + (1.0 - flip) * sv1
    xn0 = x0 + dt * sv0
    xn1 = x1 + dt * sv1
    v[2 * p] = u0
    x[2 * p] = xn0
    v[2 * p + 1] = u1
    x[2 * p + 1] = xn1
    inside = (home[0] < xn0) & (xn0 < home[2]) & (home[1] < xn1) & (xn1 < home[3])
    away += 1 - int(inside)  # branch-free (the reference counts: particle_loads)
    s = u0 * u0 + u1 * u1
    if not np.isfinite(s):
        if bad < 0:
            bad = p
    elif s > vmax:
        vmax = s
        imax = p
    return bad, vmax, imax, bad_stress, away


@nb.njit(inline="always")
def _update_f_2d(F, q, dt, l00, l01, l10, l11):
    """F_p <- (I + dt L) F_p at F[q:q + 4] (transfer.update_f_row's order); returns the new
    F_p."""
    f00, f01, f10, f11 = F[q], F[q + 1], F[q + 2], F[q + 3]
    g00 = f00 + dt * l00 * f00 + dt * l01 * f10
    g01 = f01 + dt * l00 * f01 + dt * l01 * f11
    g10 = f10 + dt * l10 * f00 + dt * l11 * f10
    g11 = f11 + dt * l10 * f01 + dt * l11 * f11
    F[q] = g00
    F[q + 1] = g01
    F[q + 2] = g10
    F[q + 3] = g11
    return g00, g01, g10, g11


@nb.njit(inline="always")
def _store_stress(stress, stress0, p, s00, s01, s10, s11, bad_stress):
    """stress_p = s (+ the prestress sigma_0 unless None; both flat); the first particle
    with a non-finite stress."""
    q = 4 * p
    if stress0 is not None:
        s00 += stress0[q]
        s01 += stress0[q + 1]
        s10 += stress0[q + 2]
        s11 += stress0[q + 3]
    stress[q] = s00
    stress[q + 1] = s01
    stress[q + 2] = s10
    stress[q + 3] = s11
    if bad_stress < 0 and not (np.isfinite(s00) and np.isfinite(s01)
                               and np.isfinite(s10) and np.isfinite(s11)):
        bad_stress = p
    return bad_stress


@nb.njit(inline="always")
def g2p_2d(w1d, npd, fold, x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L,
           B, elastic, stress0, home):
    """transfer.apic_b (``B`` not None), transfer.g2p_blend with L and explicit.speed_check
    in one pass, the weights evaluated on the way.  ``grid``: ``gw`` >= 4 values a node,
    [v^{n+1}, a, ...].  With ``elastic`` (particle_update) L stays in registers and the
    linear-elastic update (materials.linear_elastic's operations in its order) and the
    stress's finiteness check follow in the same pass.  Every per-particle and
    per-node array is flat (module docstring).  Returns (first non-finite particle or -1,
    max |v_p|, its particle, first particle with a non-finite stress or -1, the new
    positions not strictly inside the box ``home``: particle_update)."""
    n = x.shape[0] // 2
    inv_h = 1.0 / h
    lo0 = lo[0]
    lo1 = lo[1]
    nc0 = ncell[0]
    nc1 = ncell[1]
    shared = param.shape[0] != n or n == 1
    wx = np.empty(npd)
    dwx = np.empty(npd)
    wy = np.empty(npd)
    dwy = np.empty(npd)
    gx = gsize[0]
    bad = -1
    bad_stress = -1
    vmax = 0.0
    imax = 0
    away = 0
    for p in range(n):
        r = 0 if shared else p
        bx, by, inside = _weights(w1d, npd, fold, x[2 * p], x[2 * p + 1], lo0, lo1, inv_h,
                                  nc0, nc1, param[r, 0], param[r, 1], wx, dwx, wy, dwy)
        node0 = (bx - gstart[0]) + (by - gstart[1]) * gx
        x0 = x[2 * p]
        x1 = x[2 * p + 1]
        sv0 = sv1 = sa0 = sa1 = 0.0
        l00 = l01 = l10 = l11 = 0.0
        b00 = b01 = b10 = b11 = 0.0
        for b in range(npd):
            wyb = wy[b]
            dy = dwy[b]
            for a in range(npd):
                if not (inside or (0 <= bx + a <= nc0 and 0 <= by + b <= nc1)):
                    continue  # off the grid: the cache pads it with zero weight
                k = gw * (node0 + a + b * gx)
                wgt = wx[a] * wyb
                g0 = dwx[a] * wyb * inv_h
                g1 = wx[a] * dy * inv_h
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
                if B is not None:  # B_p = sum_i w_ip v_i (x_i - x_p)^T at the old position
                    r0 = lo0 + h * (bx + a) - x0
                    r1 = lo1 + h * (by + b) - x1
                    b00 += wgt * u0 * r0
                    b01 += wgt * u0 * r1
                    b10 += wgt * u1 * r0
                    b11 += wgt * u1 * r1
        if B is not None:
            B[4 * p] = b00
            B[4 * p + 1] = b01
            B[4 * p + 2] = b10
            B[4 * p + 3] = b11
        bad, vmax, imax, bad_stress, away = particle_update(
            p, x0, x1, sv0, sa0, sv1, sa1, l00, l01, l10, l11, dt, flip, x, v, L, elastic,
            stress0, home, bad, vmax, imax, bad_stress, away)
    return bad, np.sqrt(vmax), imax, bad_stress, away


# ---------------------------------------------------------------- per-shape wrappers
# Two per shape (P2G, G2P).  The variants are the arguments' types: an affine momentum
# part, APIC's B_p, a material updated in G2P are None when absent, and numba compiles (and
# caches) one specialisation per combination a run calls, with the absent branches pruned
# at compile time (a cold numba cache compiles each in 1-4 s).  Arguments: see p2g_2d and
# g2p_2d.


@nb.njit(cache=True)
def p2g_linear(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
               stress, body, gravity, out):
    return p2g_2d(linear_1d, 2, False, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_linear(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
               stress0, home):
    return g2p_2d(linear_1d, 2, False, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_ugimp(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
              stress, body, gravity, out):
    return p2g_2d(gimp_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_ugimp(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
              stress0, home):
    return g2p_2d(gimp_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_cpgimp(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
               stress, body, gravity, out):
    return p2g_2d(cpgimp_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_cpgimp(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
               stress0, home):
    return g2p_2d(cpgimp_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_bspline2(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
                 stress, body, gravity, out):
    return p2g_2d(bspline2_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_bspline2(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
                 stress0, home):
    return g2p_2d(bspline2_1d, 3, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


@nb.njit(cache=True)
def p2g_bspline3(x, lo, h, ncell, gstart, gsize, param, mass, v, affine, affine_kind, vol0, F,
                 stress, body, gravity, out):
    return p2g_2d(bspline3_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, mass, v,
                  affine, affine_kind, vol0, F, stress, body, gravity, out)


@nb.njit(cache=True)
def g2p_bspline3(x, lo, h, ncell, gstart, gsize, param, grid, gw, dt, flip, v, L, B, elastic,
                 stress0, home):
    return g2p_2d(bspline3_1d, 4, True, x, lo, h, ncell, gstart, gsize, param, grid, gw,
                  dt, flip, v, L, B, elastic, stress0, home)


def kernels(shape_name, affine):
    """The (P2G, G2P) pair of a tensor-product shape or CPDI1 (without an affine part), or
    None for other shapes; the linear
    hat's kernels with the weights in registers (petscmpm.fused_linear) where they apply:
    P2G without an affine part (``affine`` False); its G2P hands a run with B_p to the
    generic kernel itself."""
    base = {"cpgimp_stretch": "cpgimp"}.get(shape_name, shape_name)
    if base == "cpdi1":  # the corner weights from the half vectors (petscmpm.fused_cpdi)
        from petscmpm import fused_cpdi

        return None if affine else (fused_cpdi.p2g_cpdi1, fused_cpdi.g2p_cpdi1)
    if base not in ("linear", "ugimp", "cpgimp", "bspline2", "bspline3"):
        return None
    p2g, g2p = globals()[f"p2g_{base}"], globals()[f"g2p_{base}"]
    if base == "linear":
        from petscmpm import fused_linear

        if not affine:
            p2g = fused_linear.p2g_linear
        g2p = fused_linear.g2p_linear
    return p2g, g2p


