"""Lamé's thick-walled cylinder under internal pressure: the axisymmetric verification.

A cylinder a <= r <= b, of height H between two rollers (plane strain in z), linear
elastic, under an internal pressure p ramped up over ``-lame_ramp`` seconds and held, with
local damping bringing it to rest (``-mpm_local_damping``).  Lamé (e.g. Timoshenko &
Goodier, Theory of Elasticity, §33), plane strain:

    sigma_rr = A - B / r^2,   sigma_tt = A + B / r^2,   A = p a^2 / (b^2 - a^2),  B = A b^2
    u_r = (1 + nu) / E [(1 - 2 nu) A r + B / r]

The pressure acts on the grid nodes of the inner face r = a (a grid line: ``-lame_inner``
must be a multiple of h) as nodal forces per radian, f_r = p a dz_i with dz_i the node's
tributary height (h, h/2 at the rollers), so they add up to p a H.
Errors at the particles (current radius r_p):

    stress_rms_rel = sqrt(sum V (d sigma_rr^2 + d sigma_tt^2) / sum V (sigma_rr^2 + sigma_tt^2))
    displacement_rms_rel = sqrt(sum V (u_p - u_r(R_p))^2 / sum V u_r(R_p)^2)
"""

from __future__ import annotations

import numpy as np

from petscmpm.case import Case
from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.particles import REAL

OPTIONS = (
    Option("lame_inner", "real", 0.5, "inner radius a [m]", minimum=0.0, strict_min=True),
    Option("lame_outer", "real", 1.0, "outer radius b [m]", minimum=0.0, strict_min=True),
    Option("lame_height", "real", 0.25, "height H of the slice between the rollers [m]",
           minimum=0.0, strict_min=True),
    Option("lame_margin", "real", 0.25, "empty grid beyond the outer radius [m]",
           minimum=0.0),
    Option("lame_pressure", "real", 1.0e3, "internal pressure p [Pa]"),
    Option("lame_ramp", "real", 0.1, "the pressure grows linearly over this time [s]",
           minimum=0.0),
)


class LameCylinder(Case):
    name = "lame_cylinder"
    prefix = "lame_"
    shape_options = ("lame_inner", "lame_outer", "lame_height", "lame_margin")
    dims = (2,)
    default_material = "linear_elastic"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        (self.a, self.b, self.H, self.margin, self.p,
         self.ramp) = self.read_options(reader, OPTIONS)
        if self.b <= self.a:
            raise UserError(f"option -lame_outer: value {self.b:g} is not allowed; it must "
                            f"exceed -lame_inner {self.a:g}")

    def domain(self):
        return (0.0, 0.0), (self.b + self.margin, self.H)

    def boundary_conditions(self):
        return {"xmin": "roller", "ymin": "roller", "ymax": "roller"}

    def region(self):
        return lambda X: (X[:, 0] >= self.a) & (X[:, 0] <= self.b)

    def fields(self):
        return [("X0", 2, REAL)]

    def initialize(self, sim):
        if not sim.geometry.hoop:
            raise UserError("option -mpm_geometry: value 'plane' is not allowed with case "
                            "lame_cylinder; use axisymmetric")
        h = sim.h
        if abs(self.a / h - round(self.a / h)) > 1e-9 * self.a / h:
            raise UserError(f"option -lame_inner: value {self.a:g} is not allowed with "
                            f"-mpm_h {h:g}; the inner face must be a grid line (a multiple "
                            "of h)")
        with sim.particles.access("x", "X0") as (x, X0):
            X0[:] = x
        xy = sim.grid.owned_node_coordinates().reshape(-1, 2)
        self.pattern = np.zeros_like(xy)
        face = np.abs(xy[:, 0] - self.a) < 1e-9 * h
        edge = (np.abs(xy[:, 1]) < 1e-9 * h) | (np.abs(xy[:, 1] - self.H) < 1e-9 * h)
        self.pattern[face, 0] = self.a * np.where(edge[face], 0.5 * h, h)
        sim.assembly.nodal_load = np.zeros_like(xy)

    def pressure(self, time):
        return self.p * (1.0 if self.ramp <= 0 else min(time / self.ramp, 1.0))

    def body_force(self, sim, time):
        """The inner face's nodal forces at ``time`` (the ramped pressure)."""
        sim.assembly.nodal_load[:] = self.pressure(time) * self.pattern

    def exact(self, sim, r):
        A = self.p * self.a**2 / (self.b**2 - self.a**2)
        B = A * self.b**2
        return A - B / r**2, A + B / r**2

    def errors(self, sim, time):
        mat = sim.material
        E, nu = mat.E, mat.nu
        A = self.p * self.a**2 / (self.b**2 - self.a**2)
        B = A * self.b**2
        with sim.particles.access("x", "X0", "vol0", "stress", "stress_zz") as (x, X, v0, s, stt):
            srr, sth = self.exact(sim, x[:, 0])
            ur = (1.0 + nu) / E * ((1.0 - 2.0 * nu) * A * X[:, 0] + B / X[:, 0])
            u = x[:, 0] - X[:, 0]
            sums = np.array([
                (v0[:, 0] * ((s[:, 0] - srr) ** 2 + (stt[:, 0] - sth) ** 2)).sum(),
                (v0[:, 0] * (srr**2 + sth**2)).sum(),
                (v0[:, 0] * (u - ur) ** 2).sum(), (v0[:, 0] * ur**2).sum()])
        e = sim.mpi.allreduce(sums)
        return {"stress_rms_rel": float(np.sqrt(e[0] / e[1])),
                "displacement_rms_rel": float(np.sqrt(e[2] / e[3]))}

    def summary(self, sim):
        return {"lame": {"inner": self.a, "outer": self.b, "pressure": self.p,
                         "u_inner_exact": float(
                             (1 + sim.material.nu) / sim.material.E * self.p * self.a**2
                             / (self.b**2 - self.a**2)
                             * ((1 - 2 * sim.material.nu) * self.a + self.b**2 / self.a))}}
