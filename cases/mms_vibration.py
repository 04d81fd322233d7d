"""Axis-aligned vibration manufactured solution (seed §5.4.1, eq. 148-151; Steffen et al. 2008).

On the unit bar (1D), the unit square (2D) or the unit cube (3D), with c = sqrt(E / rho_0):
    u_x = A sin(2 pi X) sin(c pi t)                   (eq. 148)
    u_y = A sin(2 pi Y) sin(c pi t + pi)              (2D form)
    u_z = A sin(2 pi Z) sin(c pi t + pi/2)            (3D: eq. 148 component by component;
                                                       the third phase makes each axis differ)
F is diagonal, F_aa = 1 + 2 pi A cos(2 pi X_a) sin(c pi t + phi_a) (eq. 150), and the body
force that makes this an exact solution of rho_0 u_tt = Div P + rho_0 b with the
neo-Hookean P (eq. 145) is, per component (eq. 151 generalised to lambda != 0):
    b_a = u_tt,a - (1/rho_0) dP_aa/dF_aa * dF_aa/dX_a,   dF_aa/dX_a = -4 pi^2 u_a,
    dP_aa/dF_aa = mu (1 + 1/F_aa^2) + lambda (1 - ln J) / F_aa^2.
The seed's Table 6 lists Lamé constants that belong to nu = 0.3 with nu = 0; we use nu = 0,
for which c^2 = E / rho_0 = (lambda + 2 mu) / rho_0 (docs/cases.md).
"""

from __future__ import annotations

import math

import numpy as np

from cases.errors import rms_errors
from petscmpm.case import Case
from petscmpm.grid import FACES
from petscmpm.options import Option
from petscmpm.particles import REAL

OPTIONS = (
    Option("mms_amplitude", "real", 1.0e-4, "displacement amplitude A [m]", minimum=0.0),
)


class MMSVibration(Case):
    name = "mms_vibration"
    prefix = "mms_"
    dims = (1, 2, 3)
    default_material = "neo_hookean"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.declare(*OPTIONS)
        self.A = reader.get("mms_amplitude")
        self.phase = np.array([0.0, math.pi, 0.5 * math.pi][:dim])

    def boundary_conditions(self):
        # u_a = 0 on the faces normal to a: fixed ends in 1D, rollers on the square and cube
        kind = "fixed" if self.dim == 1 else "roller"
        return {f: kind for f in FACES[: 2 * self.dim]}

    def fields(self):
        return [("X0", self.dim, REAL), ("body_force", self.dim, REAL)]

    # -------------------------------------------------------- exact solution
    def _c(self, sim):
        return math.sqrt(sim.material.E / sim.material.density)

    def exact(self, sim, X, t):
        """u, v (n, dim) and the Cauchy stress (n, dim*dim) at reference positions X."""
        c, A, d = self._c(sim), self.A, self.dim
        arg = c * math.pi * t + self.phase
        s2 = np.sin(2 * math.pi * X)
        u = A * s2 * np.sin(arg)
        v = A * c * math.pi * s2 * np.cos(arg)
        Fd = 1.0 + 2 * math.pi * A * np.cos(2 * math.pi * X) * np.sin(arg)
        J = np.prod(Fd, axis=1)
        mu, lam = sim.material.mu, sim.material.lam
        sig = np.zeros((X.shape[0], d * d))
        for a in range(d):  # sigma = [mu (B - I) + lambda ln J I] / J, B = diag(F_aa^2) (eq. 146)
            sig[:, a * d + a] = (mu * (Fd[:, a] ** 2 - 1.0) + lam * np.log(J)) / J
        return u, v, sig, Fd, J

    def initialize(self, sim):
        with sim.particles.access("X0", "v", "F") as (X, v, F):
            u0, v0, _, Fd, _ = self.exact(sim, X, 0.0)
            v[:] = v0
            F[:] = 0.0
            for a in range(self.dim):
                F[:, a * self.dim + a] = Fd[:, a]
        with sim.particles.access("x", "X0") as (x, X):
            x[:] = X + u0

    def body_force(self, sim, time):
        c = self._c(sim)
        mu, lam, rho = sim.material.mu, sim.material.lam, sim.material.density
        with sim.particles.access("X0", "body_force") as (X, b):
            u, _, _, Fd, J = self.exact(sim, X, time)
            dPdF = mu * (1.0 + 1.0 / Fd**2) + lam * (1.0 - np.log(J))[:, None] / Fd**2
            b[:] = -(c * math.pi) ** 2 * u + dPdF * 4 * math.pi**2 * u / rho

    def errors(self, sim, time):
        return rms_errors(sim, lambda X: self.exact(sim, X, time)[:3])
