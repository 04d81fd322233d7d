"""Compressible neo-Hookean solid (seed eq. 145-146).

P = mu (F - F^-T) + lambda ln J F^-T,   sigma = P F^T / J = [mu (B - I) + lambda ln J I] / J,
W = mu/2 (tr C - d - 2 ln J) + lambda/2 (ln J)^2, in 3D, with F_33 = 1 in 2D (plane
strain) and F_22 = F_33 = 1 in 1D (uniaxial strain).  A prestressed scene adds its initial stress
sigma_0 to sigma (an additive prestress; the implicit tangent leaves out its geometric part).
"""

from __future__ import annotations

import math

import numba as nb

from petscmpm.materials import implicit_kernels as ik
from petscmpm.materials.base import ElasticBase, row
from petscmpm.transfer import det, update_deformation_gradient


@nb.njit(cache=True)
def _stress(F, lame, stress0, stress):
    """Cauchy stress from F; ``lame`` rows [lambda, mu], ``stress0`` (n, dd) or empty."""
    n, dd = F.shape
    dim = 1 if dd == 1 else 2 if dd == 4 else 3
    pre = stress0.shape[0] == n and n > 0
    for p in range(n):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        if dim == 1:
            J = F[p, 0]
            stress[p, 0] = (mu * (J * J - 1.0) + lam * math.log(J)) / J
        elif dim == 3:
            J = det(F[p], 3)
            lnJ = math.log(J)
            for a in range(3):  # B = F F^T
                for b in range(a, 3):
                    bab = F[p, 3 * a] * F[p, 3 * b] + F[p, 3 * a + 1] * F[p, 3 * b + 1] \
                        + F[p, 3 * a + 2] * F[p, 3 * b + 2]
                    s = mu * bab / J
                    if a == b:
                        s += (lam * lnJ - mu) / J
                    stress[p, 3 * a + b] = s
                    stress[p, 3 * b + a] = s
        else:
            f0, f1, f2, f3 = F[p, 0], F[p, 1], F[p, 2], F[p, 3]
            J = f0 * f3 - f1 * f2
            lnJ = math.log(J)
            b00 = f0 * f0 + f1 * f1
            b01 = f0 * f2 + f1 * f3
            b11 = f2 * f2 + f3 * f3
            stress[p, 0] = (mu * (b00 - 1.0) + lam * lnJ) / J
            stress[p, 1] = mu * b01 / J
            stress[p, 2] = mu * b01 / J
            stress[p, 3] = (mu * (b11 - 1.0) + lam * lnJ) / J
        if pre:
            for a in range(dd):
                stress[p, a] += stress0[p, a]


@nb.njit(cache=True)
def _energy(vol0, F, lame):
    n, dd = F.shape
    dim = 1 if dd == 1 else 2 if dd == 4 else 3
    e = 0.0
    for p in range(n):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        trc = 0.0
        for a in range(dd):
            trc += F[p, a] * F[p, a]
        J = F[p, 0] if dim == 1 else F[p, 0] * F[p, 3] - F[p, 1] * F[p, 2] if dim == 2 \
            else det(F[p], 3)
        lnJ = math.log(J)
        e += vol0[p, 0] * (0.5 * mu * (trc - dim - 2.0 * lnJ) + 0.5 * lam * lnJ * lnJ)
    return e


class NeoHookean(ElasticBase):
    name = "neo_hookean"
    total_form = True

    def update(self, particles, L, dt):
        """F <- (I + dt L) F (seed eq. 11), then the stress from F; L None: stress only."""
        with particles.access("F", "stress") as (F, s), self.lame(particles) as lame, \
                self.stress0(particles) as s0:
            if L is not None:
                update_deformation_gradient(L, dt, F)
            _stress(F, lame, s0, s)

    def strain_energy(self, particles) -> float:
        with particles.access("vol0", "F") as (v0, F), self.lame(particles) as lame:
            return _energy(v0, F, lame)

    # ------------------------------------------------------------- implicit
    def trial(self, particles, H, state):
        """Trial F and Cauchy stress for displacement-increment gradients H (not committed)."""
        with particles.access("F") as F:
            ik.trial_kinematics(H, F, state["F"])
        with self.lame(particles) as lame, self.stress0(particles) as s0:
            _stress(state["F"], lame, s0, state["stress"])

    def tangent(self, particles, H, state, out):
        with particles.access("F") as F, self.lame(particles) as lame:
            ik.neo_hookean_tangent(state["F"], F, lame, out)

    def commit(self, particles, state):
        with particles.access("F", "stress") as (F, s):
            F[:] = state["F"]
            s[:] = state["stress"]
