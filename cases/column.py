"""Laterally confined column under self-weight (issue 5).

Column of height l0 and width w on a fixed base, rollers on both sides, free top, gravity
-g e_y, neo-Hookean (or linear elastic).  In 3D (-mpm_dim 3) the column is w x w x l0,
vertical along z with rollers on its four sides: the same uniaxial strain, so the same
exact solution with Y the vertical reference coordinate (z).  Uniaxial strain makes the exact stress
independent of the constitutive law in the reference coordinate Y:
    sigma_yy(Y) = -rho_0 g (l0 - Y)
(the first Piola-Kirchhoff P_yy balances the weight below... above Y, and for
F = diag(1, F_yy) the Cauchy sigma_yy equals P_yy).  Error (issue 5):
    e = sum_p |sigma_yy,p - sigma_yy(Y_p)| V_p / (V_0 rho_0 g l0),  V_0 = total volume.
Displacement (issue 18): the vertical stretch lambda(Y) = F_yy solves the uniaxial-strain
law with P_yy = sigma_yy(Y): for the neo-Hookean solid mu (lambda^2 - 1) + lam ln lambda =
sigma_yy(Y) lambda (Newton from lambda = 1), for small-strain elasticity
lambda = 1 + sigma_yy / (lam + 2 mu); u_y(Y) = int_0^Y (lambda - 1) dY (Gauss-Legendre), and
    displacement_rms = sqrt(sum_p V_p^0 (u_p - u_y(Y_p))^2 / V_0) / |u_y(l0)|.
stress_recovered_normalised is the stress error of the double-mapped stress
(petscmpm/recovery.py).
"""

from __future__ import annotations

import numpy as np

from petscmpm.case import Case
from petscmpm.grid import FACES
from petscmpm.options import Option
from petscmpm.particles import REAL

OPTIONS = (
    Option("column_height", "real", 1.0, "column height l0 [m]", minimum=0.0, strict_min=True),
    Option("column_width", "real", 0.125, "column width [m]", minimum=0.0, strict_min=True),
    Option("column_E", "real", 1.0e5, "Young's modulus [Pa]", minimum=0.0, strict_min=True),
    Option("column_nu", "real", 0.3, "Poisson's ratio", minimum=-1.0, maximum=0.499,
           strict_min=True),
    Option("column_rho", "real", 1000.0, "density rho_0 [kg/m^3]", minimum=0.0,
           strict_min=True),
    Option("column_g", "real", 10.0, "gravitational acceleration g [m/s^2]", minimum=0.0),
)


class Column(Case):
    name = "column"
    prefix = "column_"
    shape_options = ("column_height", "column_width")  # set the domain/region
    dims = (2, 3)
    default_material = "neo_hookean"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        self.l0, self.width, self.E, self.nu, self.rho, self.g = self.read_options(reader, OPTIONS)

    def domain(self):
        return (0.0,) * self.dim, (self.width,) * (self.dim - 1) + (self.l0,)

    def boundary_conditions(self):
        """Rollers on the sides, the base (the lowest face of the last axis) fixed."""
        sides = {f: "roller" for f in FACES[: 2 * (self.dim - 1)]}
        return {**sides, FACES[2 * self.dim - 2]: "fixed", FACES[2 * self.dim - 1]: "free"}

    def material_parameters(self):
        return {"E": self.E, "nu": self.nu, "density": self.rho}

    def gravity(self):
        return (0.0,) * (self.dim - 1) + (-self.g,)

    def fields(self):
        return [("X0", self.dim, REAL)]

    def exact_syy(self, Y):
        return -self.rho * self.g * (self.l0 - Y)

    def stretch(self, Y, material):
        """Exact lambda = F_yy(Y) of the confined column under its full weight."""
        s = self.exact_syy(np.asarray(Y, dtype=float))
        lam, mu = material.lam, material.mu
        if material.name != "neo_hookean":
            return 1.0 + s / (lam + 2.0 * mu)
        x = np.ones_like(s)
        for _ in range(50):  # Newton on f = mu (x^2 - 1) + lam ln x - s x
            f = mu * (x * x - 1.0) + lam * np.log(x) - s * x
            x = x - f / (2.0 * mu * x + lam / x - s)
        return x

    def exact_uy(self, Y, material, order=24):
        """u_y(Y) = int_0^Y (lambda - 1) dY, Gauss-Legendre with ``order`` points."""
        t, w = np.polynomial.legendre.leggauss(order)
        Y = np.asarray(Y, dtype=float)
        pts = 0.5 * Y[:, None] * (t[None, :] + 1.0)
        return 0.5 * Y * ((self.stretch(pts, material) - 1.0) @ w)

    def errors(self, sim, time):
        from petscmpm.recovery import recovered_stress

        rec = recovered_stress(sim)
        d = self.dim
        z, zz = d - 1, d * d - 1  # the vertical axis and its normal stress component
        with sim.particles.access("X0", "x", "stress", "vol0", "F") as (X, x, s, v0, F):
            J = F[:, 0] * F[:, 3] - F[:, 1] * F[:, 2] if d == 2 else \
                np.linalg.det(F.reshape(-1, 3, 3))
            vol = v0[:, 0] * J
            exact = self.exact_syy(X[:, z])
            du = (x[:, z] - X[:, z]) - self.exact_uy(X[:, z], sim.material)
            loc = np.array([np.sum(np.abs(s[:, zz] - exact) * vol),
                            v0[:, 0].sum(), float(np.sum(v0[:, 0] * du * du)),
                            np.sum(np.abs(rec[:, zz] - exact) * vol),
                            float(np.max(1 - F[:, zz], initial=0.0))])
        tot = sim.mpi.allreduce(loc[:4])
        strain = sim.mpi.allreduce(loc[4], op=_max())
        top = abs(float(self.exact_uy(np.array([self.l0]), sim.material)[0]))
        scale = tot[1] * self.rho * self.g * self.l0
        return {"stress_normalised": float(tot[0] / scale),
                "stress_recovered_normalised": float(tot[3] / scale),
                "displacement_rms": float(np.sqrt(tot[2] / tot[1]) / top),
                "max_vertical_compression": float(strain)}


def _max():
    from mpi4py import MPI

    return MPI.MAX
