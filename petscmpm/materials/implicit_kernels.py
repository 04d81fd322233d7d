"""Trial states and consistent tangents for the implicit stepper.

An implicit step solves for nodal displacement increments Δu.  With H_p = Σ_i Δu_i ⊗ ∇w_ip
(gradient on the configuration at the start of the step, n) and F_Δ = I + H_p, the internal
force on the configuration n is
    f_i = -Σ_p V_p^n P_Δ,p ∇w_ip,     P_Δ = det(F_Δ) σ(F_Δ F^n) F_Δ^{-T}
(the first Piola-Kirchhoff stress relative to configuration n), which is exactly what the
shared P2G computes when handed P_Δ as "stress" with the committed F (V_p^n = J^n V_p^0).
Its derivative is the tangent A_Δ,aAbB = ∂P_Δ,aA / ∂H_bB, so that
    K_{ia,jb} = Σ_p V_p^n (∇w_ip)_A A_Δ,aAbB (∇w_jp)_B.
Neo-Hookean (seed eq. 145): P = μ(F - F^-T) + λ ln J F^-T,
    ∂P_aJ/∂F_kL = μ δ_ak δ_JL + (μ - λ ln J) F^-1_Jk F^-1_La + λ F^-1_Ja F^-1_Lk,
and with F = F_Δ F^n:  A_Δ,aAbB = (1/J^n) Σ_JL ∂P_aJ/∂F_bL F^n_AJ F^n_BL.
Linear elasticity (small strain): P_Δ = σ(ε^n + sym H), A = λ δ_aA δ_bB + μ(δ_ab δ_AB + δ_aB δ_Ab).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def _inv(F, dim, out):
    """out = F^-1 (row-major, by cofactors); returns det F."""
    if dim == 1:
        out[0] = 1.0 / F[0]
        return F[0]
    if dim == 3:
        c0 = F[4] * F[8] - F[5] * F[7]
        c1 = F[5] * F[6] - F[3] * F[8]
        c2 = F[3] * F[7] - F[4] * F[6]
        J = F[0] * c0 + F[1] * c1 + F[2] * c2
        out[0] = c0 / J
        out[1] = (F[2] * F[7] - F[1] * F[8]) / J
        out[2] = (F[1] * F[5] - F[2] * F[4]) / J
        out[3] = c1 / J
        out[4] = (F[0] * F[8] - F[2] * F[6]) / J
        out[5] = (F[2] * F[3] - F[0] * F[5]) / J
        out[6] = c2 / J
        out[7] = (F[1] * F[6] - F[0] * F[7]) / J
        out[8] = (F[0] * F[4] - F[1] * F[3]) / J
        return J
    J = F[0] * F[3] - F[1] * F[2]
    out[0] = F[3] / J
    out[1] = -F[1] / J
    out[2] = -F[2] / J
    out[3] = F[0] / J
    return J


@nb.njit(cache=True)
def trial_kinematics(H, Fn, Ft):
    """F_trial = (I + H) F^n for every particle."""
    n, dd = H.shape
    dim = 1 if dd == 1 else 2 if dd == 4 else 3
    for p in range(n):
        for a in range(dim):
            for b in range(dim):
                s = Fn[p, a * dim + b]
                for c in range(dim):
                    s += H[p, a * dim + c] * Fn[p, c * dim + b]
                Ft[p, a * dim + b] = s


@nb.njit(cache=True)
def relative_pk1(H, sigma, P):
    """P_Δ = det(I + H) σ (I + H)^{-T}."""
    n, dd = H.shape
    dim = 1 if dd == 1 else 2 if dd == 4 else 3
    Fd = np.empty(dd)
    Fi = np.empty(dd)
    for p in range(n):
        for a in range(dd):
            Fd[a] = H[p, a]
        for a in range(dim):
            Fd[a * dim + a] += 1.0
        J = _inv(Fd, dim, Fi)
        for a in range(dim):
            for A in range(dim):
                s = 0.0
                for b in range(dim):
                    s += sigma[p, a * dim + b] * Fi[A * dim + b]  # (F^-T)_bA = F^-1_Ab
                P[p, a * dim + A] = J * s


@nb.njit(cache=True)
def neo_hookean_tangent(Ft, Fn, lame, T):
    """A_Δ (n, dim^4), index ((a*dim + A)*dim + b)*dim + B, for the neo-Hookean solid;
    ``lame`` rows [λ, μ] (one, or one per particle)."""
    n, dd = Ft.shape
    dim = 1 if dd == 1 else 2 if dd == 4 else 3
    Fi = np.empty(dd)
    Fn_inv = np.empty(dd)
    A0 = np.empty(dd * dd)
    for p in range(n):
        q = p if lame.shape[0] > 1 else 0
        lam, mu = lame[q, 0], lame[q, 1]
        J = _inv(Ft[p], dim, Fi)
        Jn = _inv(Fn[p], dim, Fn_inv)
        c = mu - lam * math.log(J)
        for a in range(dim):
            for Jx in range(dim):
                for k in range(dim):
                    for L in range(dim):
                        v = c * Fi[Jx * dim + k] * Fi[L * dim + a] \
                            + lam * Fi[Jx * dim + a] * Fi[L * dim + k]
                        if a == k and Jx == L:
                            v += mu
                        A0[((a * dim + Jx) * dim + k) * dim + L] = v
        for a in range(dim):
            for A in range(dim):
                for b in range(dim):
                    for B in range(dim):
                        s = 0.0
                        for Jx in range(dim):
                            for L in range(dim):
                                s += A0[((a * dim + Jx) * dim + b) * dim + L] \
                                    * Fn[p, A * dim + Jx] * Fn[p, B * dim + L]
                        T[p, ((a * dim + A) * dim + b) * dim + B] = s / Jn


@nb.njit(cache=True)
def linear_elastic_tangent(n, dim, lame, T):
    """A = lambda d_aA d_bB + mu (d_ab d_AB + d_aB d_Ab); ``lame`` rows [lambda, mu]."""
    for p in range(n):
        q = p if lame.shape[0] > 1 else 0
        lam, mu = lame[q, 0], lame[q, 1]
        for a in range(dim):
            for A in range(dim):
                for b in range(dim):
                    for B in range(dim):
                        v = 0.0
                        if a == A and b == B:
                            v += lam
                        if a == b and A == B:
                            v += mu
                        if a == B and A == b:
                            v += mu
                        T[p, ((a * dim + A) * dim + b) * dim + B] = v


@nb.njit(cache=True)
def linear_elastic_trial(H, eps_n, lame, sigma0, eps_t, sigma):
    """ε_trial = ε^n + sym H, σ = σ_0 + λ tr ε I + 2 μ ε (plane strain / uniaxial strain);
    ``lame`` rows [λ, μ] (one, or one per particle), ``sigma0`` (n, dd) or empty."""
    n, dd = H.shape
    dim = 1 if dd == 1 else 2 if dd == 4 else 3
    pre = sigma0.shape[0] == n and n > 0
    for p in range(n):
        q = p if lame.shape[0] > 1 else 0
        lam, mu = lame[q, 0], lame[q, 1]
        tr = 0.0
        for a in range(dim):
            for b in range(dim):
                e = eps_n[p, a * dim + b] + 0.5 * (H[p, a * dim + b] + H[p, b * dim + a])
                eps_t[p, a * dim + b] = e
                if a == b:
                    tr += e
        for a in range(dd):
            sigma[p, a] = 2.0 * mu * eps_t[p, a] + (sigma0[p, a] if pre else 0.0)
        for a in range(dim):
            sigma[p, a * dim + a] += lam * tr
