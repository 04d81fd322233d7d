"""Mohr-Coulomb for drained soil: non-associated, perfectly plastic, plane strain and 3D.

Tension positive, principal stresses sigma_1 >= sigma_2 >= sigma_3 of the 3D stress (the
in-plane pair and the carried out-of-plane sigma_zz).  Yield surface and plastic potential
(de Souza Neto, Peric & Owen 2008, "Computational Methods for Plasticity", ch. 8):

    f = (sigma_1 - sigma_3) + (sigma_1 + sigma_3) sin(phi) - 2 c cos(phi),
    g = (sigma_1 - sigma_3) + (sigma_1 + sigma_3) sin(psi),

with an optional tension cut-off sigma_1 <= T (Rankine, -mpm_mc_tension; applied first, then
Mohr-Coulomb on its result) and optional linear softening of c and phi from their peak to
their residual values as the accumulated plastic shear strain xi grows to xi_r, evaluated
at the xi of the step's start (lagged: the step's return and tangent are those of a
perfectly plastic model with that strength).  The return mapping works in principal
stresses (isotropic elasticity keeps the trial eigenvectors): the main plane, the two
edges (sigma_1 = sigma_2 or sigma_2 = sigma_3, two planes active) and the apex
sigma = c cot(phi) I, each selected by the ordering of the returned principal stresses and
the sign of the multipliers.  The
consistent tangent is that of the return as an isotropic function of the trial stress
(de Souza Neto et al., appendix A): in principal space dsigma_i/dsigma^tr_j = I - D n_g
(n_f^T A^-1) per active set, and in plane the spin term (sigma_a - sigma_b)/(sigma^tr_a -
sigma^tr_b) (I_s - E_a x E_a - E_b x E_b); times the elastic C.  In 3D the same return
acts on the trial's Jacobi eigenvalues with the spin terms of all three eigenpairs
(``return_tangent_3d``).  The explicit update integrates the stress in the Jaumann rate form
of the Tresca model before the return.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.errors import UserError
from petscmpm.materials.base import row
from petscmpm.materials.plane_plastic import PlanePlastic
from petscmpm.materials.spectral import eigenvalues, jacobi
from petscmpm.options import Option
from petscmpm.transfer import update_f_row

OPTIONS = (
    Option("mpm_mc_c", "real", 1.0e4, "Mohr-Coulomb: cohesion c' [Pa]", minimum=0.0),
    Option("mpm_mc_phi", "real", 30.0, "Mohr-Coulomb: friction angle phi' [deg]",
           minimum=0.0, maximum=89.9),
    Option("mpm_mc_psi", "real", 0.0, "Mohr-Coulomb: dilatancy angle psi [deg] (<= phi; "
           "psi = phi is associated flow)", minimum=0.0, maximum=89.9),
    Option("mpm_mc_tension", "real", -1.0, "Mohr-Coulomb: tension cut-off T on the largest "
           "principal stress [Pa] (default: none, the apex c cot phi)", minimum=0.0),
    Option("mpm_mc_softening_strain", "real", 0.0, "Mohr-Coulomb: accumulated plastic shear "
           "strain xi_r at which c and phi reach their residual values (linear softening; 0 = "
           "none)", minimum=0.0),
    Option("mpm_mc_c_residual", "real", 0.0, "Mohr-Coulomb: residual cohesion [Pa]",
           minimum=0.0),
    Option("mpm_mc_phi_residual", "real", 0.0, "Mohr-Coulomb: residual friction angle [deg] "
           "(>= -mpm_mc_psi)", minimum=0.0, maximum=89.9),
)
# per-particle parameter rows of the kernels:
#   [c, sin phi, cos phi, sin psi, T, c_res, phi_res (rad), xi_r, phi (rad)]
PARAMS = ("mc_c", "mc_phi", "mc_psi", "mc_tension")
NO_CUTOFF = 1e300


# ------------------------------------------------------------ principal-space returns
@nb.njit(cache=True, inline="always")
def _dn(lam, mu, n, out):
    """out = D n for the isotropic elastic D in principal space: lam tr(n) + 2 mu n_i."""
    t = n[0] + n[1] + n[2]
    for i in range(3):
        out[i] = lam * t + 2.0 * mu * n[i]


@nb.njit(cache=True)
def principal_return(s, lam, mu, c, sphi, cphi, spsi, T, out, Ds):
    """Return of sorted principal trial stresses s (s0 >= s1 >= s2) onto the tension
    cut-off and the Mohr-Coulomb surface; ``out`` the returned stresses, ``Ds`` (3x3)
    d out / d s.  Returns (kind, plastic shear strain increment): kind 0 elastic,
    1 plane, 2 edge, 3 apex, +10 if the tension cut-off was active."""
    sr = s.copy()
    DR = np.eye(3)
    kind = 0
    # Rankine cut-off: principal stresses above T are set to T with the elastic coupling
    if s[0] > T:
        k = 1
        while k < 3 and s[k] > T:
            k += 1
        # D_AA dg = s_A - T for the k largest; the others s_o - D_oA dg
        # (2 mu I + lam 1 1^T)^-1 = (I - lam / (2 mu + k lam) 1 1^T) / (2 mu)  (Sherman-Morrison)
        Ainv = np.empty((k, k))
        for i in range(k):
            for j in range(k):
                Ainv[i, j] = ((1.0 if i == j else 0.0) - lam / (2.0 * mu + k * lam)) / (2.0 * mu)
        dg = np.zeros(k)
        for i in range(k):
            for j in range(k):
                dg[i] += Ainv[i, j] * (s[j] - T)
        for i in range(3):
            sub = 0.0
            for j in range(k):
                sub += (lam + (2.0 * mu if i == j else 0.0)) * dg[j]
            sr[i] = s[i] - sub
        # d sr / d s = I - D_:A Ainv E_A
        for i in range(3):
            for m in range(k):
                v = 0.0
                for j in range(k):
                    v += (lam + (2.0 * mu if i == j else 0.0)) * Ainv[j, m]
                DR[i, m] -= v
        kind = 10
    nfa = np.array([1.0 + sphi, 0.0, -(1.0 - sphi)])
    nga = np.array([1.0 + spsi, 0.0, -(1.0 - spsi)])
    fa = nfa[0] * sr[0] + nfa[2] * sr[2] - 2.0 * c * cphi
    scale = abs(sr[0]) + abs(sr[2]) + 2.0 * c * cphi + 1e-300
    if fa <= 1e-14 * scale:
        out[:] = sr
        Ds[:, :] = DR
        return kind, _shear(s, sr, out, lam, mu, DR, kind)
    Dga = np.empty(3)
    _dn(lam, mu, nga, Dga)
    a = nfa[0] * Dga[0] + nfa[2] * Dga[2]
    dga = fa / a
    for i in range(3):
        out[i] = sr[i] - dga * Dga[i]
    DM = np.eye(3)
    if out[0] >= out[1] >= out[2]:
        for i in range(3):
            for j in range(3):
                DM[i, j] -= Dga[i] * nfa[j] / a
        kind += 1
    else:
        # edge: the neighbouring plane (sigma_2 as the largest, or as the smallest)
        if out[1] > out[0]:
            nfb = np.array([0.0, 1.0 + sphi, -(1.0 - sphi)])
            ngb = np.array([0.0, 1.0 + spsi, -(1.0 - spsi)])
        else:
            nfb = np.array([1.0 + sphi, -(1.0 - sphi), 0.0])
            ngb = np.array([1.0 + spsi, -(1.0 - spsi), 0.0])
        Dgb = np.empty(3)
        _dn(lam, mu, ngb, Dgb)
        fb = nfb[0] * sr[0] + nfb[1] * sr[1] + nfb[2] * sr[2] - 2.0 * c * cphi
        A11 = nfa[0] * Dga[0] + nfa[1] * Dga[1] + nfa[2] * Dga[2]
        A12 = nfa[0] * Dgb[0] + nfa[1] * Dgb[1] + nfa[2] * Dgb[2]
        A21 = nfb[0] * Dga[0] + nfb[1] * Dga[1] + nfb[2] * Dga[2]
        A22 = nfb[0] * Dgb[0] + nfb[1] * Dgb[1] + nfb[2] * Dgb[2]
        det = A11 * A22 - A12 * A21
        i11, i12, i21, i22 = A22 / det, -A12 / det, -A21 / det, A11 / det
        g1 = i11 * fa + i12 * fb
        g2 = i21 * fa + i22 * fb
        for i in range(3):
            out[i] = sr[i] - g1 * Dga[i] - g2 * Dgb[i]
        apex = g1 < 0.0 or g2 < 0.0
        if sphi > 0.0 and out[0] > c * cphi / sphi * (1.0 + 1e-12) + 1e-12:
            apex = True
        if not apex:
            for i in range(3):
                for j in range(3):
                    DM[i, j] -= (Dga[i] * (i11 * nfa[j] + i12 * nfb[j])
                                 + Dgb[i] * (i21 * nfa[j] + i22 * nfb[j]))
            kind += 2
        else:  # the apex: sigma = c cot(phi) I, fixed
            p = c * cphi / sphi if sphi > 0.0 else 0.0
            for i in range(3):
                out[i] = p
                for j in range(3):
                    DM[i, j] = 0.0
            kind += 3
    for i in range(3):
        for j in range(3):
            v = 0.0
            for m in range(3):
                v += DM[i, m] * DR[m, j]
            Ds[i, j] = v
    return kind, _shear(s, sr, out, lam, mu, DR, kind)


@nb.njit(cache=True, inline="always")
def _shear(s, sr, out, lam, mu, DR, kind):
    """Plastic (engineering) shear strain of the step: max - min of the principal plastic
    strain increment D^-1 (s - out)."""
    if kind == 0:
        return 0.0
    K3 = 3.0 * lam + 2.0 * mu
    ds = np.empty(3)
    for i in range(3):
        ds[i] = s[i] - out[i]
    tr = ds[0] + ds[1] + ds[2]
    e = np.empty(3)
    for i in range(3):  # D^-1 ds = (ds - lam / (3 lam + 2 mu) tr ds) / (2 mu)
        e[i] = (ds[i] - lam / K3 * tr) / (2.0 * mu)
    return max(e[0], e[1], e[2]) - min(e[0], e[1], e[2])


@nb.njit(cache=True, inline="always")
def strength(prm, q, xi):
    """(c, sin phi, cos phi) at the accumulated plastic shear strain xi: linear from the
    peak to the residual values over 0 <= xi <= xi_r, residual beyond (xi_r = 0: peak)."""
    if prm[q, 7] <= 0.0:
        return prm[q, 0], prm[q, 1], prm[q, 2]
    f = max(0.0, 1.0 - xi / prm[q, 7])
    c = prm[q, 5] + (prm[q, 0] - prm[q, 5]) * f
    phi = prm[q, 6] + (prm[q, 8] - prm[q, 6]) * f
    return c, math.sin(phi), math.cos(phi)


# --------------------------------------------------------- the plane-strain return
W = np.array([1.0, 1.0, 1.0, 2.0])  # double-contraction weights of (xx, yy, zz, xy)


@nb.njit(cache=True)
def mc_return(sxx, syy, szz, sxy, lam, mu, c, sphi, cphi, spsi, T, out, M, want_M=True):
    """Return of the trial stress (xx, yy, zz, xy) into ``out``; ``M`` (4x4) d out / d
    trial on components (xx, yy, zz, xy), formed only if ``want_M``.  Returns (kind,
    plastic shear increment)."""
    m = 0.5 * (sxx + syy)
    d = 0.5 * (sxx - syy)
    r = math.sqrt(d * d + sxy * sxy)
    # elastic fast path: no allocation, no eigenprojections (most points of a run)
    smax = max(m + r, szz)
    smin = min(m - r, szz)
    f = (smax - smin) + (smax + smin) * sphi - 2.0 * c * cphi
    if smax <= T and f <= 1e-14 * (abs(smax) + abs(smin) + 2.0 * c * cphi + 1e-300):
        out[0], out[1], out[2], out[3] = sxx, syy, szz, sxy
        if want_M:
            for i in range(4):
                for j in range(4):
                    M[i, j] = 1.0 if i == j else 0.0
        return 0, 0.0
    if r > 0.0:
        c2, s2 = d / r, sxy / r
    else:
        c2, s2 = 1.0, 0.0
    # eigenprojections (xx, yy, zz, xy) of the major (a) and minor (b) in-plane stress
    Ea = np.array([0.5 * (1.0 + c2), 0.5 * (1.0 - c2), 0.0, 0.5 * s2])
    Eb = np.array([0.5 * (1.0 - c2), 0.5 * (1.0 + c2), 0.0, -0.5 * s2])
    Ez = np.array([0.0, 0.0, 1.0, 0.0])
    p = np.array([m + r, m - r, szz])
    order = np.argsort(-p, kind="mergesort")
    s = p[order]
    sout = np.empty(3)
    Ds = np.empty((3, 3))
    kind, dxi = principal_return(s, lam, mu, c, sphi, cphi, spsi, T, sout, Ds)
    pout = np.empty(3)
    Dp = np.empty((3, 3))
    for i in range(3):
        pout[order[i]] = sout[i]
        for j in range(3):
            Dp[order[i], order[j]] = Ds[i, j]
    E = (Ea, Eb, Ez)
    for k in range(4):
        out[k] = pout[0] * Ea[k] + pout[1] * Eb[k] + pout[2] * Ez[k]
    if not want_M:
        return kind, dxi
    for i in range(4):
        for j in range(4):
            v = 0.0
            for a in range(3):
                for b in range(3):
                    v += Dp[a, b] * E[a][i] * E[b][j] * W[j]
            M[i, j] = v
    # in-plane spin: (s'_a - s'_b)/(s_a - s_b) (I_s - Ea x Ea - Eb x Eb), its limit at a
    # double root being d s'_a/d s_a - d s'_a/d s_b
    if p[0] - p[1] > 1e-12 * (abs(p[0]) + abs(p[1]) + 1e-300):
        coef = (pout[0] - pout[1]) / (p[0] - p[1])
    else:
        coef = Dp[0, 0] - Dp[0, 1]
    for i in (0, 1, 3):
        for j in (0, 1, 3):
            v = (1.0 if i == j else 0.0) - (Ea[i] * Ea[j] + Eb[i] * Eb[j]) * W[j]
            M[i, j] += coef * v
    return kind, dxi


# -------------------------------------------------------------------- updates
@nb.njit(cache=True)
def _update(L, dt, lame, prm, F, stress, szz, xi):
    """Explicit: F, Jaumann-rate elastic trial stress and the return, in place (L with a
    fifth column: the hoop rate of an axisymmetric run)."""
    hoop = L.shape[1] > 4
    Fn = np.empty(4)
    out = np.empty(4)
    M = np.empty((4, 4))
    for p in range(stress.shape[0]):
        update_f_row(L, dt, F, p, 2, Fn)
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        q = row(prm, p)
        d00, d11 = L[p, 0], L[p, 3]
        dzz = L[p, 4] if hoop else 0.0  # axisymmetric: the hoop rate v_r / r
        d01 = 0.5 * (L[p, 1] + L[p, 2])
        w = 0.5 * (L[p, 1] - L[p, 2])
        tr = d00 + d11 + dzz
        a, c, b = stress[p, 0], stress[p, 1], stress[p, 3]
        # Jaumann: W sigma - sigma W = [[2 w c, w (b - a)], [w (b - a), -2 w c]]
        na = a + dt * (lam * tr + 2.0 * mu * d00 + 2.0 * w * c)
        nb_ = b + dt * (lam * tr + 2.0 * mu * d11 - 2.0 * w * c)
        nc = c + dt * (2.0 * mu * d01 + w * (b - a))
        nz = szz[p, 0] + dt * (lam * tr + 2.0 * mu * dzz)
        c_, sp, cp = strength(prm, q, xi[p, 0])  # softening lagged: the step's start
        _, dxi = mc_return(na, nb_, nz, nc, lam, mu, c_, sp, cp, prm[q, 3], prm[q, 4], out,
                           M, False)
        stress[p, 0], stress[p, 3], szz[p, 0] = out[0], out[1], out[2]
        stress[p, 1] = stress[p, 2] = out[3]
        xi[p, 0] += dxi


@nb.njit(cache=True, inline="always")
def jaumann_trial_3d(L, p, dt, lam, G, stress, dvol, out):
    """out (9) = sigma_p + dt (lam tr D' I + 2 G D' + W sigma - sigma W), the Jaumann-rate
    elastic trial of a 3D stress, D' = D + (dvol / 3) I (a closing tension gap's rate),
    W = (L - L^T) / 2; made exactly symmetric."""
    div = L[p, 0] + L[p, 4] + L[p, 8] + dvol
    for a in range(3):
        for b in range(3):
            d_ab = 0.5 * (L[p, 3 * a + b] + L[p, 3 * b + a]) + (dvol / 3.0 if a == b else 0.0)
            spin = 0.0  # (W sigma - sigma W)_ab
            for k in range(3):
                spin += 0.5 * (L[p, 3 * a + k] - L[p, 3 * k + a]) * stress[p, 3 * k + b] \
                    - stress[p, 3 * a + k] * 0.5 * (L[p, 3 * k + b] - L[p, 3 * b + k])
            out[3 * a + b] = stress[p, 3 * a + b] + dt * (
                2.0 * G * d_ab + (lam * div if a == b else 0.0) + spin)
    for a in range(3):
        for b in range(a + 1, 3):
            m = 0.5 * (out[3 * a + b] + out[3 * b + a])
            out[3 * a + b] = m
            out[3 * b + a] = m


@nb.njit(cache=True)
def principal_return_3d(trial, lam, mu, c, sphi, cphi, spsi, T, stress, p, A, V, s, sout,
                        Ds):
    """The principal return of a 3D trial stress (9) into row p of ``stress``; returns the
    plastic shear strain increment.  The yield check takes the closed-form principal
    stresses (materials.spectral); only a point at or beyond the surface finds its
    eigenvectors (Jacobi) and gets sigma = sum_i sigma'_i n_i n_i^T (isotropy: the trial's
    axes).  ``A``, ``V``, ``Ds`` (3, 3) and ``s``, ``sout`` (3) scratch."""
    e0, _, e2 = eigenvalues(trial[0], trial[4], trial[8], trial[1], trial[2], trial[5])
    f = (e0 - e2) + (e0 + e2) * sphi - 2.0 * c * cphi
    # clearly elastic by the closed form (its eigenvalues err by up to ~1e-8 of the stress
    # near a double root, Smith's acos): the rest go the exact Jacobi way, whose return
    # decides elastic or plastic itself
    margin = 1e-7 * (abs(e0) + abs(e2) + 2.0 * c * cphi + 1e-300)
    if e0 <= T - margin and f <= -margin:
        for a in range(9):
            stress[p, a] = trial[a]
        return 0.0
    return spectral_return(trial, lam, mu, c, sphi, cphi, spsi, T, stress, p, A, V, s, sout,
                           Ds)[1]


@nb.njit(cache=True)
def spectral_return(trial, lam, mu, c, sphi, cphi, spsi, T, stress, p, A, V, s, sout, Ds):
    """The return of a 3D trial stress (9) on its Jacobi eigenvalues ``s`` (eigenvectors
    the columns of ``V``) into row p of ``stress``, sigma = sum_i sigma'_i n_i n_i^T in
    descending order; returns (that order of the eigenvalues, the plastic shear strain
    increment), ``sout`` the returned and ``Ds`` the sorted d sigma' / d s."""
    for a in range(3):
        for b in range(3):
            A[a, b] = trial[3 * a + b]
    jacobi(A, V)
    for i in range(3):
        s[i] = A[i, i]
    order = np.argsort(-s)
    _, dxi = principal_return(s[order], lam, mu, c, sphi, cphi, spsi, T, sout, Ds)
    for a in range(3):
        for b in range(3):
            v = 0.0
            for i in range(3):
                k = order[i]
                v += sout[i] * V[a, k] * V[b, k]
            stress[p, 3 * a + b] = v
    return order, dxi


@nb.njit(cache=True)
def _update_3d(L, dt, lame, prm, F, stress, xi):
    """Explicit 3D: F, the Jaumann-rate elastic trial stress and the principal return, in
    place."""
    Fn, trial = np.empty(9), np.empty(9)
    A, V, Ds = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    s, sout = np.empty(3), np.empty(3)
    for p in range(stress.shape[0]):
        update_f_row(L, dt, F, p, 3, Fn)
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        q = row(prm, p)
        jaumann_trial_3d(L, p, dt, lam, mu, stress, 0.0, trial)
        c_, sp, cp = strength(prm, q, xi[p, 0])  # softening lagged: the step's start
        xi[p, 0] += principal_return_3d(trial, lam, mu, c_, sp, cp, prm[q, 3], prm[q, 4],
                                        stress, p, A, V, s, sout, Ds)


@nb.njit(inline="always")
def small_strain_trial(H, lam, mu, stress_n, szz_n, p):
    """The trial stress (xx, yy, zz, xy) sigma^n + C : sym(H_p) of plane strain."""
    tr = H[p, 0] + H[p, 3]
    return (stress_n[p, 0] + lam * tr + 2.0 * mu * H[p, 0],
            stress_n[p, 3] + lam * tr + 2.0 * mu * H[p, 3],
            szz_n[p, 0] + lam * tr,
            stress_n[p, 1] + mu * (H[p, 1] + H[p, 2]))


@nb.njit(inline="always")
def return_tangent(M, lam, mu, CH, tangent, p):
    """Row p of d sigma / d H (n, 16) = M C_H: the return's derivative M on components
    (xx, yy, zz, xy) times the small-strain trial's C_H = d trial / d H (00, 01, 10, 11);
    CH is (4, 4) scratch, zero off the entries set here."""
    CH[0, 0], CH[0, 3] = lam + 2.0 * mu, lam
    CH[1, 0], CH[1, 3] = lam, lam + 2.0 * mu
    CH[2, 0], CH[2, 3] = lam, lam
    CH[3, 1], CH[3, 2] = mu, mu
    for rr, comp in ((0, 0), (1, 3), (2, 3), (3, 1)):  # sigma_00, 01, 10, 11
        for j in range(4):
            v = 0.0
            for k in range(4):
                v += M[comp, k] * CH[k, j]
            tangent[p, rr * 4 + j] = v


@nb.njit(cache=True)
def _trial_implicit(H, lame, prm, stress_n, szz_n, xi_n, stress, szz, xi, tangent):
    """Small-strain trial sigma^n + C : sym(H), the return, and the consistent tangent
    d sigma / d H (n, 16) = M C_H."""
    out = np.empty(4)
    M = np.empty((4, 4))
    CH = np.zeros((4, 4))  # d trial (xx, yy, zz, xy) / d H (00, 01, 10, 11)
    for p in range(H.shape[0]):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        q = row(prm, p)
        a, b, z, c = small_strain_trial(H, lam, mu, stress_n, szz_n, p)
        c_, sp, cp = strength(prm, q, xi_n[p, 0])  # lagged softening: the tangent of the
        _, dxi = mc_return(a, b, z, c, lam, mu, c_, sp, cp, prm[q, 3],  # step's strength
                           prm[q, 4], out, M)
        stress[p, 0], stress[p, 3], szz[p, 0] = out[0], out[1], out[2]
        stress[p, 1] = stress[p, 2] = out[3]
        xi[p, 0] = xi_n[p, 0] + dxi
        return_tangent(M, lam, mu, CH, tangent, p)


# ------------------------------------------------------------- implicit, 3D
@nb.njit(cache=True, inline="always")
def small_strain_trial_3d(H, lam, mu, stress_n, p, out):
    """out (9) = sigma^n + lam tr(H) I + mu (H + H^T), the small-strain trial in 3D."""
    tr = H[p, 0] + H[p, 4] + H[p, 8]
    for a in range(3):
        for b in range(3):
            out[3 * a + b] = stress_n[p, 3 * a + b] + mu * (H[p, 3 * a + b] + H[p, 3 * b + a]) \
                + (lam * tr if a == b else 0.0)


@nb.njit(cache=True)
def return_tangent_3d(trial, lam, mu, c, sphi, cphi, spsi, T, stress, tangent, p, A, V, s,
                      sout, Ds, Dp, pout):
    """The principal return of a 3D small-strain trial (9) into row p of ``stress`` and its
    consistent tangent d sigma / d H into row p of ``tangent`` (81, index (a*3 + A)*9 +
    b*3 + B); returns the plastic shear strain increment.  With the trial's eigenvectors
    n_k and eigenvalues s_k, the returned sigma = sum_k s'_k n_k n_k^T is an isotropic
    function of the trial (de Souza Neto et al. 2008, appendix A):
        d sigma = sum_kl (d s'_k / d s_l) (n_l . dT n_l) n_k n_k^T
                + sum_{k<l} (s'_k - s'_l) / (s_k - s_l) (n_k . dT n_l) (n_k n_l^T + n_l n_k^T),
    the quotient's limit at a double root d s'_k/d s_k - d s'_k/d s_l; and the trial's
    dT / dH_bB = lam d_bB I + mu (e_b e_B^T + e_B e_b^T).  ``A``, ``V``, ``Ds``, ``Dp``
    (3, 3) and ``s``, ``sout``, ``pout`` (3) scratch."""
    order, dxi = spectral_return(trial, lam, mu, c, sphi, cphi, spsi, T, stress, p, A, V, s,
                                 sout, Ds)
    for i in range(3):  # back to the eigenvectors' own (unsorted) order
        pout[order[i]] = sout[i]
        for j in range(3):
            Dp[order[i], order[j]] = Ds[i, j]
    for b in range(3):
        for B in range(3):
            col = 3 * b + B
            for a in range(9):
                tangent[p, 9 * a + col] = 0.0
            for k in range(3):
                dk = 0.0  # d s'_k = sum_l Dp_kl (n_l . dT n_l)
                for m in range(3):
                    dk += Dp[k, m] * ((lam if b == B else 0.0) + 2.0 * mu * V[b, m] * V[B, m])
                for a in range(3):
                    for aa in range(3):
                        tangent[p, 9 * (3 * a + aa) + col] += dk * V[a, k] * V[aa, k]
            for k, m in ((0, 1), (0, 2), (1, 2)):
                if abs(s[k] - s[m]) > 1e-12 * (abs(s[k]) + abs(s[m]) + 1e-300):
                    coef = (pout[k] - pout[m]) / (s[k] - s[m])
                else:
                    coef = Dp[k, k] - Dp[k, m]
                t = coef * mu * (V[b, k] * V[B, m] + V[B, k] * V[b, m])  # n_k . dT n_m
                for a in range(3):
                    for aa in range(3):
                        tangent[p, 9 * (3 * a + aa) + col] += t * (
                            V[a, k] * V[aa, m] + V[a, m] * V[aa, k])
    return dxi


@nb.njit(inline="always")
def principal_trial_3d(law, H, lame, prm, stress_n, xi_n, stress, xi, tangent):
    """The implicit 3D trial of the principal-surface models: the small-strain trial
    sigma^n + C : sym(H), the principal return and its consistent tangent
    (``return_tangent_3d``) with the strength ``law(prm, q, xi^n)`` = (c, sin phi, cos phi,
    sin psi, tension), the softening lagged as in plane strain.  Inlined into each model's
    cached kernel (the law a compile-time constant, as the 1D kernels of petscmpm.fused)."""
    trial = np.empty(9)
    A, V, Ds, Dp = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    s, sout, pout = np.empty(3), np.empty(3), np.empty(3)
    for p in range(H.shape[0]):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        q = row(prm, p)
        small_strain_trial_3d(H, lam, mu, stress_n, p, trial)
        c_, sp, cp, spsi, tension = law(prm, q, xi_n[p, 0])
        xi[p, 0] = xi_n[p, 0] + return_tangent_3d(trial, lam, mu, c_, sp, cp, spsi, tension,
                                                  stress, tangent, p, A, V, s, sout, Ds, Dp,
                                                  pout)


@nb.njit(inline="always")
def _strength_3d(prm, q, xi):
    """``strength`` with sin psi and the tension cut-off (principal_trial_3d's law)."""
    c_, sp, cp = strength(prm, q, xi)
    return c_, sp, cp, prm[q, 3], prm[q, 4]


@nb.njit(cache=True)
def _trial_implicit_3d(H, lame, prm, stress_n, xi_n, stress, xi, tangent):
    principal_trial_3d(_strength_3d, H, lame, prm, stress_n, xi_n, stress, xi, tangent)


class MohrCoulomb(PlanePlastic):
    name = "mohr_coulomb"
    dims = (2, 3)  # plane strain, and 3D (the 3D principal return and its tangent)
    axisymmetric_capable = True
    params_field = "mc_params"
    profile_parameters = ("E", "nu", "density", "mc_c", "mc_phi", "mc_psi", "mc_tension")

    def __init__(self, reader, dim, given=None):
        super().__init__(reader, dim, given)
        self.check_dim(reader, dim)
        reader.declare(*OPTIONS)
        self.c = reader.get("mpm_mc_c")
        self.phi = reader.get("mpm_mc_phi")
        self.psi = reader.get("mpm_mc_psi")
        self.tension = reader.get("mpm_mc_tension")
        if self.psi > self.phi:
            raise UserError(f"option -mpm_mc_psi: value {self.psi:g} is not allowed; the "
                            f"dilatancy angle must not exceed -mpm_mc_phi {self.phi:g}")
        self.xi_r = reader.get("mpm_mc_softening_strain")
        self.c_res, self.phi_res = self.c, self.phi
        if self.xi_r > 0:
            self.c_res = reader.get("mpm_mc_c_residual")
            self.phi_res = reader.get("mpm_mc_phi_residual")
            if self.psi > self.phi_res:
                raise UserError(f"option -mpm_mc_phi_residual: value {self.phi_res:g} is not "
                                f"allowed; it must not fall below -mpm_mc_psi {self.psi:g}")

    def _row(self):
        phi, psi = math.radians(self.phi), math.radians(self.psi)
        T = self.tension if self.tension >= 0 else NO_CUTOFF
        return np.array([[self.c, math.sin(phi), math.cos(phi), math.sin(psi), T,
                          self.c_res, math.radians(self.phi_res), self.xi_r, phi]])

    def set_own_profiles(self, rows, values):
        if not self.profiled - {"E", "nu", "density"}:
            return
        n = rows.local_size
        base = self._row()[0]
        c = values.get("mc_c", np.full(n, self.c))
        phi = np.radians(values.get("mc_phi", np.full(n, self.phi)))
        psi = np.radians(values.get("mc_psi", np.full(n, self.psi)))
        T = values.get("mc_tension", np.full(n, base[4]))
        if np.any(psi > phi + 1e-15):
            raise UserError("option -body_..._profile_mc_psi: the dilatancy angle exceeds "
                            "the friction angle somewhere along the profile")
        with rows.access("mc_params") as prm:
            prm[:, 0], prm[:, 1], prm[:, 2] = c, np.sin(phi), np.cos(phi)
            prm[:, 3], prm[:, 4] = np.sin(psi), T
            prm[:, 5], prm[:, 6], prm[:, 7], prm[:, 8] = base[5], base[6], base[7], phi

    def update(self, particles, L, dt):
        if L is None:
            return
        if self.dim == 3:
            with particles.access("F", "stress", "plastic_shear_strain") as (F, s, xi), \
                    self.lame(particles) as lame, self.parameters(particles) as prm:
                _update_3d(L, dt, lame, prm, F, s, xi)
            return
        with particles.access("F", "stress", "stress_zz", "plastic_shear_strain") as (
                F, s, szz, xi), self.lame(particles) as lame, self.parameters(particles) as prm:
            _update(L, dt, lame, prm, F, s, szz, xi)

    @staticmethod
    def trial_kernel(*args):
        _trial_implicit(*args)

    @staticmethod
    def trial_kernel_3d(*args):
        _trial_implicit_3d(*args)

    def describe(self) -> dict:
        d = super().describe()
        d.update({"c": self.c, "phi": self.phi, "psi": self.psi,
                  "tension": self.tension if self.tension >= 0 else None})
        if self.xi_r > 0:
            d.update({"c_residual": self.c_res, "phi_residual": self.phi_res,
                      "softening_strain": self.xi_r})
        return d
