"""Particle-to-grid and grid-to-particle kernels (numba, no Python loops).

P2G (seed eq. 5-9; Sulsky et al. 1994), into a ghosted local array of layout
``[m, m*vec_1, ..., m*vec_k, f_int, f_ext]`` (dof = 1 + (k + 2) dim):
    m_i      = sum_p w_ip m_p
    (m v)_i  = sum_p w_ip m_p (v_p + C_p (x_i - x_p))     affine projections (eq. 50-52):
        AFFINE_GIVEN  C_p given (the particle velocity gradient, eq. 50)
        AFFINE_APIC   C_p = B_p D_p^-1 with D_p = sum_i w_ip r r^T at this transfer's
                      positions (Jiang et al. 2015/2017; exact angular momentum)
        AFFINE_APIC_GRADIENT  m_p B_p grad w_ip, the same for multilinear weights, where
                      w_ip D_p^-1 r = grad w_ip but D_p is singular on the nodes
    f^int_i  = -sum_p V_p sigma_p . grad w_ip,           V_p = J_p V_p^0
    f^ext_i  = sum_p w_ip m_p (g + b_p)
G2P kernels (seed eq. 14-15, 45-47, 53): the FLIP/PIC blend, the velocity gradient and the
APIC affine matrix (Jiang et al. 2015).
"""

from __future__ import annotations

import numba as nb
import numpy as np

MASS_MOMENTUM = 1  # P2G mode bits
FORCES = 2
AFFINE_NONE, AFFINE_GIVEN, AFFINE_APIC, AFFINE_APIC_GRADIENT = 0, 1, 2, 3


@nb.njit(cache=True, inline="always")
def det(F, dim):
    if dim == 1:
        return F[0]
    if dim == 2:
        return F[0] * F[3] - F[1] * F[2]
    return (F[0] * (F[4] * F[8] - F[5] * F[7]) - F[1] * (F[3] * F[8] - F[5] * F[6])
            + F[2] * (F[3] * F[7] - F[4] * F[6]))


@nb.njit(cache=True, inline="always")
def no_gradient(gw, p, k, dim):
    """Whether stencil slot k of particle p has no gradient (a shape that touches fewer
    nodes than its stencil pads the rest)."""
    for a in range(dim):
        if gw[p, k, a] != 0.0:
            return False
    return True


@nb.njit(cache=True, inline="always")
def node_offset(idx, x, nodes, dim, r):
    """r = x_i - x_p for local node index ``idx``; ``nodes`` (local nodes, dim) holds the
    coordinates of the ghosted local nodes (Grid.local_nodes: a load, where decoding the
    index costs an integer division per direction, 3 per node in 3D)."""
    for a in range(dim):
        r[a] = nodes[idx, a] - x[a]


@nb.njit(cache=True)
def p2g(idx, w, gw, mass, vecs, affine, affine_kind, x, nodes, h, vol0, F, stress, body,
        gravity, r0, szz, mode, out):
    """Accumulate the P2G layout (see module doc) of every particle into ``out``.

    ``vecs`` (n, k*dim): particle vectors mapped mass-weighted (velocity first); ``affine``
    (n, dim*dim): C_p or B_p of the affine correction added to the first vector, of kind
    ``affine_kind`` (AFFINE_*);
    ``body`` (n, dim) or (0, dim): without body forces and with the mass block f_ext is
    left to the caller (m_i g from the nodal mass, ``residual.ResidualAssembly``); ``mode``
    bits MASS_MOMENTUM and FORCES select the blocks.
    Axisymmetric runs (petscmpm.axisymmetry) pass the initial radii ``r0`` (n, 1) and the
    hoop stresses ``szz`` (n, 1): V_p = V_p^0 det F r_p / R_p and f^int_r,i -= V_p
    sigma_tt w_ip / rbar_p, rbar_p = sum_i w_ip r_i; plane runs pass (0, 1) arrays.
    Returns the first particle touching a node outside ``out`` (it is skipped: a particle
    the migration did not bring home), or -1, and the largest det F_p (at least 1).
    """
    n, nn = w.shape
    nloc = out.shape[0]
    dim = gravity.shape[0]
    nvec = vecs.shape[1] // dim
    has_body = body.shape[0] == n
    ext = has_body or not mode & MASS_MOMENTUM  # f_ext = sum_p w_ip m_p (g + b_p) here
    hoop = r0.shape[0] == n and n > 0
    o_fi = 1 + nvec * dim
    o_fe = o_fi + dim
    ba = np.empty(dim)
    r = np.empty(dim)
    C = np.zeros(dim * dim)
    Dscratch = np.zeros(dim * dim)
    jmax = 1.0
    for p in range(n):
        mp = mass[p, 0]
        J = det(F[p], dim)
        vol = vol0[p, 0] * J
        if J > jmax:  # the largest dilation: the explicit steppers' wave speed
            jmax = J
        hoop_force = 0.0
        if hoop:
            vol *= x[p, 0] / r0[p, 0]  # hoop stretch F_tt = r / R
            # 1/r at the radius the weights see, rbar = sum_i w_ip r_i (= r_p where they
            # reproduce linear fields; > 0 and consistent when a GIMP domain crosses the axis)
            rbar = 0.0
            for k in range(nn):
                node_offset(idx[p, k], x[p], nodes, dim, r)
                rbar += w[p, k] * (x[p, 0] + r[0])
            if rbar > 1e-12 * h:
                hoop_force = vol * szz[p, 0] / rbar
        if mode & MASS_MOMENTUM and affine_kind == AFFINE_GIVEN:
            for a in range(dim * dim):
                C[a] = affine[p, a]
        elif mode & MASS_MOMENTUM and affine_kind == AFFINE_APIC:
            apic_c(idx[p], w[p], affine[p], x[p], nodes, C, r, Dscratch)
        for a in range(dim):
            ba[a] = gravity[a] + (body[p, a] if has_body else 0.0)
        for k in range(nn):
            if idx[p, k] < 0 or idx[p, k] >= nloc:
                return p, jmax
        for k in range(nn):
            wk = w[p, k]
            i = idx[p, k]
            if mode & MASS_MOMENTUM:
                out[i, 0] += wk * mp
                for c in range(nvec * dim):
                    out[i, 1 + c] += wk * mp * vecs[p, c]
                if affine_kind == AFFINE_GIVEN or affine_kind == AFFINE_APIC:
                    node_offset(i, x[p], nodes, dim, r)
                    for a in range(dim):
                        s = 0.0
                        for b in range(dim):
                            s += C[a * dim + b] * r[b]
                        out[i, 1 + a] += wk * mp * s
                elif affine_kind == AFFINE_APIC_GRADIENT:
                    for a in range(dim):
                        s = 0.0
                        for b in range(dim):
                            s += affine[p, a * dim + b] * gw[p, k, b]
                        out[i, 1 + a] += mp * s
            if mode & FORCES:
                for a in range(dim):
                    s = 0.0
                    for b in range(dim):
                        s += stress[p, a * dim + b] * gw[p, k, b]
                    out[i, o_fi + a] -= vol * s
                    if ext:  # else f_ext = m_i g from the nodal mass (residual.py)
                        out[i, o_fe + a] += wk * mp * ba[a]
                if hoop:
                    out[i, o_fi] -= hoop_force * wk
    return -1, jmax


@nb.njit(cache=True)
def interpolate(idx, w, grid, col, out):
    """out_p = sum_i w_ip grid[i, col:col+dim] (dim = out.shape[1])."""
    n, nn = w.shape
    dim = out.shape[1]
    for p in range(n):
        for a in range(dim):
            s = 0.0
            for k in range(nn):
                s += w[p, k] * grid[idx[p, k], col + a]
            out[p, a] = s


@nb.njit(cache=True)
def velocity_gradient(idx, gw, grid, col, L):
    """L_p = sum_i v_i (x) grad w_ip with v_i = grid[i, col:col+dim]."""
    n, nn, dim = gw.shape
    for p in range(n):
        for a in range(dim * dim):
            L[p, a] = 0.0
        for k in range(nn):
            i = idx[p, k]
            for a in range(dim):
                va = grid[i, col + a]
                for b in range(dim):
                    L[p, a * dim + b] += va * gw[p, k, b]


@nb.njit(cache=True)
def g2p_blend(idx, w, gw, grid, dt, flip, x, v, L):
    """FLIP/PIC blend (seed eq. 14, 53; Stomakhin et al. 2013) and the position update.

    ``grid`` is (nodes, >= 2 dim): [v^{n+1}, a, ...].  v_p <- flip (v_p + dt S a)
    + (1 - flip) S v^{n+1};  x_p <- x_p + dt S v^{n+1}.  When ``L`` has a row per particle
    the velocity gradient L_p = sum_i v_i^{n+1} (x) grad w_ip is formed in the same pass.
    """
    n, nn = w.shape
    dim = x.shape[1]
    with_l = L.shape[0] == n
    for p in range(n):
        if with_l:
            for a in range(dim * dim):
                L[p, a] = 0.0
        for a in range(dim):
            sv = 0.0
            sa = 0.0
            for k in range(nn):
                i = idx[p, k]
                va = grid[i, a]
                sv += w[p, k] * va
                sa += w[p, k] * grid[i, dim + a]
                if with_l:
                    for b in range(dim):
                        L[p, a * dim + b] += va * gw[p, k, b]
            v[p, a] = flip * (v[p, a] + dt * sa) + (1.0 - flip) * sv
            x[p, a] += dt * sv


@nb.njit(cache=True)
def apic_b(idx, w, grid, x, nodes, B):
    """APIC G2P: B_p = sum_i w_ip v_i (x_i - x_p)^T at the transfer's positions (seed eq. 52;
    Jiang et al. 2015), with v_i = grid[i, :dim]."""
    n, nn = w.shape
    dim = x.shape[1]
    r = np.empty(dim)
    for p in range(n):
        for a in range(dim * dim):
            B[p, a] = 0.0
        for k in range(nn):
            i = idx[p, k]
            node_offset(i, x[p], nodes, dim, r)
            for a in range(dim):
                for b in range(dim):
                    B[p, a * dim + b] += w[p, k] * grid[i, a] * r[b]


@nb.njit(cache=True)
def apic_c(idx, w, B, x, nodes, C, r, D):
    """C = B D^-1 for one particle, D = sum_i w_ip r r^T at its current position; ``r``
    (dim) and ``D`` (dim^2) are the caller's scratch (no allocation per particle)."""
    nn = w.shape[0]
    dim = x.shape[0]
    for a in range(dim * dim):
        D[a] = 0.0
    for k in range(nn):
        node_offset(idx[k], x, nodes, dim, r)
        for a in range(dim):
            for b in range(dim):
                D[a * dim + b] += w[k] * r[a] * r[b]
    if dim == 1:
        C[0] = B[0] / D[0]
        return
    if dim == 3:  # D^-1 by cofactors (D symmetric positive definite)
        c00 = D[4] * D[8] - D[5] * D[7]
        c01 = D[2] * D[7] - D[1] * D[8]
        c02 = D[1] * D[5] - D[2] * D[4]
        c11 = D[0] * D[8] - D[2] * D[6]
        c12 = D[2] * D[3] - D[0] * D[5]
        c22 = D[0] * D[4] - D[1] * D[3]
        inv_det = 1.0 / (D[0] * c00 + D[1] * (D[5] * D[6] - D[3] * D[8])
                         + D[2] * (D[3] * D[7] - D[4] * D[6]))
        inv = (c00, c01, c02, c01, c11, c12, c02, c12, c22)
        for a in range(3):
            for b in range(3):
                C[3 * a + b] = inv_det * (B[3 * a] * inv[b] + B[3 * a + 1] * inv[3 + b]
                                          + B[3 * a + 2] * inv[6 + b])
        return
    det_d = D[0] * D[3] - D[1] * D[2]
    i00 = D[3] / det_d
    i01 = -D[1] / det_d
    i11 = D[0] / det_d
    C[0] = B[0] * i00 + B[1] * i01
    C[1] = B[0] * i01 + B[1] * i11
    C[2] = B[2] * i00 + B[3] * i01
    C[3] = B[2] * i01 + B[3] * i11


@nb.njit(cache=True, inline="always")
def update_f_row(L, dt, F, p, dim, Fn):
    """F_p^{n+1} = (I + dt L_p) F_p^n for one particle (seed eq. 11); Fn is scratch."""
    for a in range(dim):
        for b in range(dim):
            s = F[p, a * dim + b]
            for c in range(dim):
                s += dt * L[p, a * dim + c] * F[p, c * dim + b]
            Fn[a * dim + b] = s
    for a in range(dim * dim):
        F[p, a] = Fn[a]


def update_deformation_gradient(L, dt, F):
    """F^{n+1} = (I + dt L) F^n for every particle (seed eq. 11)."""
    # one kernel per dimension, the dimension a compile-time constant (numba unrolls the
    # row products); only the one a run calls is compiled
    _UPDATE_F[F.shape[1]](L, dt, F)


@nb.njit(inline="always")
def _update_f(dim, L, dt, F):
    Fn = np.empty(dim * dim)
    for p in range(F.shape[0]):
        update_f_row(L, dt, F, p, dim, Fn)


@nb.njit(cache=True)
def _update_f1(L, dt, F):
    _update_f(1, L, dt, F)


@nb.njit(cache=True)
def _update_f2(L, dt, F):
    _update_f(2, L, dt, F)


@nb.njit(cache=True)
def _update_f3(L, dt, F):
    _update_f(3, L, dt, F)


_UPDATE_F = {1: _update_f1, 4: _update_f2, 9: _update_f3}  # by dim * dim (a constant)


@nb.njit(cache=True)
def kinetic_energy(mass, v):
    """sum_p m_p |v_p|^2 / 2 (seed eq. 98)."""
    e = 0.0
    for p in range(v.shape[0]):
        s = 0.0
        for a in range(v.shape[1]):
            s += v[p, a] * v[p, a]
        e += 0.5 * mass[p, 0] * s
    return e
