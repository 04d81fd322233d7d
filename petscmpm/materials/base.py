"""Common parts of the elastic materials: Lamé constants from (E, nu) and the options."""

from __future__ import annotations

import math

from petscmpm.errors import UserError
from petscmpm.options import Option

ELASTIC_OPTIONS = (
    Option("mpm_E", "real", 1.0e7, "Young's modulus E [Pa]", minimum=0.0, strict_min=True),
    Option("mpm_nu", "real", 0.0, "Poisson's ratio nu [-]", minimum=-1.0, maximum=0.5,
           strict_min=True),
    Option("mpm_density", "real", 1000.0, "initial density rho_0 [kg/m^3]", minimum=0.0,
           strict_min=True),
)


class ElasticBase:
    """Isotropic elasticity parameters; plane strain in 2D, uniaxial strain in 1D."""

    name = ""
    # gradient-like state the null-space filter projects (petscmpm/nullspace.py)
    filtered_state = ("F",)

    def __init__(self, reader, dim, given=None):
        """``given`` (from the case) fixes some of E, nu, density; their -mpm_ options are
        then not read, so setting them is an 'unused option' error."""
        reader.declare(*ELASTIC_OPTIONS)
        given = given or {}
        self.dim = dim
        self.E = given["E"] if "E" in given else reader.get("mpm_E")
        self.nu = given["nu"] if "nu" in given else reader.get("mpm_nu")
        self.density = given["density"] if "density" in given else reader.get("mpm_density")
        if self.nu >= 0.5:
            raise UserError("option -mpm_nu: value 0.5 is not allowed; an explicit compressible "
                            "model needs nu < 0.5")
        # Lamé constants (any elasticity text): mu = E / (2(1+nu)), lambda = E nu / ((1+nu)(1-2nu))
        self.mu = self.E / (2.0 * (1.0 + self.nu))
        self.lam = self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    def wave_speed(self) -> float:
        """P-wave speed sqrt((lambda + 2 mu)/rho_0) of the undeformed material."""
        return math.sqrt((self.lam + 2.0 * self.mu) / self.density)

    def fields(self):
        return []

    def initialize(self, particles):
        """Stress consistent with the particles' initial F (and strain fields)."""
        self.update(particles, None, 0.0)

    def describe(self) -> dict:
        return {"model": self.name, "E": self.E, "nu": self.nu, "density": self.density}
