"""Radial expansion of a ring, manufactured solution (seed §5.4.2, eq. 152-154; Wallstedt &
Guilkey 2008).  Quarter ring r_i <= R <= r_o (0.4 .. 0.6 m) with rollers on x = 0 and y = 0.

    u_R(R, t) = A s(t) p(R),   s = sin(c pi t / (2 r_mean)),   p = c1 R + c2 R^2 + c3 R^3,
    c1 = -6 r_i r_o / D,  c2 = 3 (r_i + r_o) / D,  c3 = -2 / D,  D = r_i^2 (r_i - 3 r_o)
(p'(r_i) = p'(r_o) = 0: traction-free rims; p(r_i) = 1, so A is the inner rim's amplitude).
F = diag(F_RR, F_TT) in the polar frame with F_RR = 1 + A s p', F_TT = 1 + A s p / R; the
neo-Hookean P_RR = mu (F_RR - 1/F_RR) + lambda ln J / F_RR (likewise TT), and the body
force is b_R = u_tt - [dP_RR/dR + (P_RR - P_TT)/R] / rho_0 (reference polar balance).
"""

from __future__ import annotations

import math

import numpy as np

from cases.disks import in_annulus, polar_points
from cases.errors import rms_errors
from petscmpm.case import Case
from petscmpm.options import Option
from petscmpm.particles import REAL

OPTIONS = (
    Option("mms_amplitude", "real", 1.0e-4, "inner-rim displacement amplitude A [m]"),
)
R_IN, R_OUT = 0.4, 0.6


def _poly(R):
    D = R_IN**2 * (R_IN - 3 * R_OUT)
    c1, c2, c3 = -6 * R_IN * R_OUT / D, 3 * (R_IN + R_OUT) / D, -2 / D
    return (c1 * R + c2 * R**2 + c3 * R**3, c1 + 2 * c2 * R + 3 * c3 * R**2,
            2 * c2 + 6 * c3 * R)


class MMSRing(Case):
    name = "mms_ring"
    prefix = "mms_"
    dims = (2,)
    default_material = "neo_hookean"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.declare(*OPTIONS)
        self.A = reader.get("mms_amplitude")

    def domain(self):
        return (0.0, 0.0), (0.8, 0.8)

    def boundary_conditions(self):
        return {"xmin": "roller", "ymin": "roller", "xmax": "free", "ymax": "free"}

    def region(self):
        return in_annulus(R_IN, R_OUT)

    def seed_points(self, h, ppc):
        # polar lattice as in the seed (N_R = 0.4/l, N_theta = 1.6/l for 2 per cell):
        # the rims are resolved, not staircased
        return polar_points(R_IN, R_OUT, 0.0, 0.5 * math.pi, h, ppc)

    def fields(self):
        return [("X0", 2, REAL), ("body_force", 2, REAL)]

    def _time(self, sim, t):
        w = math.sqrt(sim.material.E / sim.material.density) * math.pi / (R_IN + R_OUT)
        return math.sin(w * t), w * math.cos(w * t), -w * w * math.sin(w * t)

    def _polar(self, sim, X, t):
        R = np.hypot(X[:, 0], X[:, 1])
        p, dp, d2p = _poly(R)
        s, sd, sdd = self._time(sim, t)
        Frr, Ftt = 1 + self.A * s * dp, 1 + self.A * s * p / R
        return R, p, dp, d2p, s, sd, sdd, Frr, Ftt

    def exact(self, sim, X, t):
        R, p, dp, d2p, s, sd, sdd, Frr, Ftt = self._polar(sim, X, t)
        er = X / R[:, None]
        u = (self.A * s * p)[:, None] * er
        v = (self.A * sd * p)[:, None] * er
        mu, lam = sim.material.mu, sim.material.lam
        J = Frr * Ftt
        srr = (mu * (Frr**2 - 1) + lam * np.log(J)) / J  # eq. 146 in the polar frame
        stt = (mu * (Ftt**2 - 1) + lam * np.log(J)) / J
        c, sn = er[:, 0], er[:, 1]
        sig = np.stack([srr * c * c + stt * sn * sn, (srr - stt) * c * sn,
                        (srr - stt) * c * sn, srr * sn * sn + stt * c * c], axis=1)
        return u, v, sig

    def initialize(self, sim):
        with sim.particles.access("X0", "v") as (X, v):
            v[:] = self.exact(sim, X, 0.0)[1]

    def body_force(self, sim, time):
        mu, lam, rho = sim.material.mu, sim.material.lam, sim.material.density
        with sim.particles.access("X0", "body_force") as (X, b):
            R, p, dp, d2p, s, sd, sdd, Frr, Ftt = self._polar(sim, X, time)
            lnJ = np.log(Frr * Ftt)
            Prr = mu * (Frr - 1 / Frr) + lam * lnJ / Frr
            Ptt = mu * (Ftt - 1 / Ftt) + lam * lnJ / Ftt
            dFrr = self.A * s * d2p
            dFtt = self.A * s * (dp / R - p / R**2)
            dPrr = (mu * (1 + 1 / Frr**2) + lam * (1 - lnJ) / Frr**2) * dFrr \
                + lam / (Frr * Ftt) * dFtt
            bR = self.A * sdd * p - (dPrr + (Prr - Ptt) / R) / rho
            b[:] = bR[:, None] * X / R[:, None]

    def errors(self, sim, time):
        return rms_errors(sim, lambda X: self.exact(sim, X, time))
