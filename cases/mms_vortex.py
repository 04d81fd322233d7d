"""Generalized vortex manufactured solution (seed §5.4.3, eq. 155-169; Kamojjala et al. 2013).

A ring 0.75 <= R <= 1.25 m (R = |X|) turns by the radius-dependent angle
    alpha(R, t) = A h(R) sin(c pi t),   h(R) = 1 - 32 (R - 1)^2 + 256 (R - 1)^4,
so x = Q(alpha) X, every point keeps its radius, and h = h' = 0 on both rims (fixed,
traction-free).  With the shear gamma = R d(alpha)/dR = A R s h'(R), s = sin(c pi t), the
neo-Hookean Cauchy stress in the rotated polar frame is (J = 1)
    sigma_RR = 0,   sigma_Rtheta = mu gamma,   sigma_thetatheta = mu gamma^2     (eq. 162-163)
and the body force is b = a - div(sigma)/rho with a_R = -R alpha_t^2, a_theta = R alpha_tt:
    b_R     = -R alpha_t^2 + mu gamma^2 / (rho R)
    b_theta =  R alpha_tt - mu A s (3 h' + R h'') / rho                         (eq. 167-169)
both rotated to Cartesian axes with the current angle theta = Theta + alpha.
``errors`` also carries ``ring_integrity`` (cases/integrity.py): the share of particles whose
current radius lies within one radial lattice spacing of the mean radius of their lattice
layer (the particles seeded at the same R).  The exact motion keeps every radius, so it is 1;
particles torn off the ring (the seed's Fig. 97) lower it, a ring that keeps its shape
(Fig. 98) keeps it at 1 even if it drifts.  ``ring_band`` is the share inside the ring's
band widened by two nominal particle spacings s = h/ppc, R_in - 2 s <= |x| <= R_out + 2 s:
it drops when particles leave the ring and also when an intact ring drifts radially.
"""

from __future__ import annotations

import math

import numpy as np

from cases.disks import in_annulus, lattice_counts, polar_points
from cases.errors import rms_errors
from cases.integrity import ring_integrity
from petscmpm.case import Case
from petscmpm.options import Option
from petscmpm.particles import REAL

OPTIONS = (
    Option("mms_amplitude", "real", 1.0, "maximum rotation angle A [rad]"),
)
R_IN, R_OUT = 0.75, 1.25


def _h(R):
    d = R - 1.0
    return 1.0 - 32.0 * d**2 + 256.0 * d**4, -64.0 * d + 1024.0 * d**3, -64.0 + 3072.0 * d**2


class MMSVortex(Case):
    name = "mms_vortex"
    prefix = "mms_"
    dims = (2,)
    default_material = "neo_hookean"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.declare(*OPTIONS)
        self.A = reader.get("mms_amplitude")

    def domain(self):
        return (-1.5, -1.5), (1.5, 1.5)

    def region(self):
        return in_annulus(R_IN, R_OUT)

    def seed_points(self, h, ppc):
        return polar_points(R_IN, R_OUT, 0.0, 2.0 * math.pi, h, ppc)


    def fields(self):
        return [("X0", 2, REAL), ("body_force", 2, REAL)]

    def _c(self, sim):
        return math.sqrt(sim.material.E / sim.material.density)

    def _state(self, sim, X, t):
        """alpha and its rates, shear, current angle, at reference positions X."""
        c = self._c(sim)
        R = np.hypot(X[:, 0], X[:, 1])
        hR, dh, d2h = _h(R)
        w = c * math.pi
        s, co = math.sin(w * t), math.cos(w * t)
        alpha = self.A * hR * s
        return {"R": R, "h": hR, "dh": dh, "d2h": d2h, "s": s, "alpha": alpha,
                "alpha_t": self.A * hR * w * co, "alpha_tt": -self.A * hR * w * w * s,
                "gamma": self.A * R * s * dh, "theta": np.arctan2(X[:, 1], X[:, 0]) + alpha}

    def exact(self, sim, X, t):
        st = self._state(sim, X, t)
        ca, sa = np.cos(st["alpha"]), np.sin(st["alpha"])
        x = np.stack([ca * X[:, 0] - sa * X[:, 1], sa * X[:, 0] + ca * X[:, 1]], axis=1)
        v = st["alpha_t"][:, None] * np.stack([-x[:, 1], x[:, 0]], axis=1)
        mu = sim.material.mu
        srt, stt = mu * st["gamma"], mu * st["gamma"] ** 2
        cs, sn = np.cos(st["theta"]), np.sin(st["theta"])
        sxx = -2.0 * srt * cs * sn + stt * sn * sn              # eq. 166 with sigma_RR = 0
        syy = 2.0 * srt * cs * sn + stt * cs * cs
        sxy = srt * (cs * cs - sn * sn) - stt * sn * cs
        return x - X, v, np.stack([sxx, sxy, sxy, syy], axis=1)

    def initialize(self, sim):
        with sim.particles.access("X0", "v") as (X, v):
            v[:] = self.exact(sim, X, 0.0)[1]

    def body_force(self, sim, time):
        mu, rho = sim.material.mu, sim.material.density
        with sim.particles.access("X0", "body_force") as (X, b):
            st = self._state(sim, X, time)
            R = st["R"]
            bR = -R * st["alpha_t"] ** 2 + mu * st["gamma"] ** 2 / (rho * R)
            bT = R * st["alpha_tt"] - mu * self.A * st["s"] * (3 * st["dh"] + R * st["d2h"]) / rho
            cs, sn = np.cos(st["theta"]), np.sin(st["theta"])
            b[:, 0] = bR * cs - bT * sn
            b[:, 1] = bR * sn + bT * cs

    def errors(self, sim, time):
        out = rms_errors(sim, lambda X: self.exact(sim, X, time))
        nr, _ = lattice_counts(R_IN, R_OUT, 0.0, 2.0 * math.pi, sim.h, sim.ppc)
        dr = (R_OUT - R_IN) / nr
        s = sim.h / sim.ppc  # the nominal particle spacing
        with sim.particles.access("x", "X0") as (x, X):
            r = np.hypot(x[:, 0], x[:, 1])
            layer = np.clip(((np.hypot(X[:, 0], X[:, 1]) - R_IN) / dr).astype(np.int64),
                            0, nr - 1)
            inside = np.count_nonzero((r >= R_IN - 2 * s) & (r <= R_OUT + 2 * s))
            out["ring_integrity"] = ring_integrity(sim, layer, nr, r, dr)
        tot = sim.mpi.allreduce(np.array([inside, r.size], dtype=float))
        out["ring_band"] = float(tot[0] / max(tot[1], 1.0))
        return out
