"""Common parts of the elastic materials: Lamé constants from (E, nu), the options, and
what a scene may vary per particle (parameter profiles, an initial stress).

A body with a profile of E, nu or density gets the particle field ``lame`` (n, 2) =
[lambda, mu] (and its masses from the density); without one the kernels read the one
row ``[[lambda, mu]]``, so a body with constant parameters costs nothing extra.  A scene
marks materials ``prestress``: total-form models (stress from strain or F) then carry the
initial stress ``stress0`` added to their stress.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.particles import REAL

ELASTIC_OPTIONS = (
    Option("mpm_E", "real", 1.0e7, "Young's modulus E [Pa]", minimum=0.0, strict_min=True),
    Option("mpm_nu", "real", 0.0, "Poisson's ratio nu [-]", minimum=-1.0, maximum=0.5,
           strict_min=True),
    Option("mpm_density", "real", 1000.0, "initial density rho_0 [kg/m^3]", minimum=0.0,
           strict_min=True),
)


class ElasticBase:
    """Isotropic elasticity parameters; plane strain in 2D, uniaxial strain in 1D."""

    dims = (1, 2, 3)  # the -mpm_dim values the model supports (a subclass may narrow it)

    name = ""
    # gradient-like state the null-space filter projects (petscmpm/nullspace.py)
    filtered_state = ("F",)
    profile_parameters = ("E", "nu", "density")
    total_form = False  # stress computed from a strain measure (needs stress0 if prestressed)
    axisymmetric_capable = False  # has the hoop terms (petscmpm.axisymmetry)
    hoop = False  # this run is axisymmetric (set by petscmpm.axisymmetry)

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
        self._lame1 = np.array([[self.lam, self.mu]])
        self.profiled = set()
        self.prestress = False
        self._c_max = None  # largest wave speed over a profiled body (set_profiles)

    dilation_model = False  # wave_dilation is max det F (the P2G's J_max serves)

    def wave_dilation(self, particles) -> float:
        """This rank's largest dilation J (>= 1) of the P-wave speed c_0 sqrt(J) of the time
        step on the current density: max_p det F_p (a model with an opened tension gap
        counts less, ``dilation_model``)."""
        with particles.access("F") as F:
            J = F[:, 0] if F.shape[1] == 1 else F[:, 0] * F[:, 3] - F[:, 1] * F[:, 2] \
                if F.shape[1] == 4 else np.linalg.det(F.reshape(-1, 3, 3))
            return max(1.0, float(J.max(initial=1.0)))

    def wave_speed(self) -> float:
        """P-wave speed sqrt((lambda + 2 mu)/rho_0) of the undeformed material (the largest
        over the particles when a profile varies it)."""
        if self._c_max is not None:
            return self._c_max
        return math.sqrt((self.lam + 2.0 * self.mu) / self.density)

    def fields(self):
        out = []
        if self.profiled & {"E", "nu"}:
            out.append(("lame", 2, REAL))
        if self.prestress and self.total_form:
            out.append(("stress0", self.dim * self.dim, REAL))
        return out + self.own_fields()

    def own_fields(self):
        return []

    # ------------------------------------------------------------ profiles
    def check_profile(self, param, values, option):
        """Remember a profile (its values were checked against the option's range)."""
        if param == "nu" and np.any(values >= 0.5):
            raise UserError(f"option -{option}: value {','.join(f'{v:g}' for v in values)!r} "
                            "is not allowed; an explicit compressible model needs nu < 0.5")
        self.profiled.add(param)

    def set_profiles(self, rows, values):
        """Particle values of the profiled parameters (dict param -> (n,) array)."""
        n = rows.local_size
        E = values.get("E", np.full(n, self.E))
        nu = values.get("nu", np.full(n, self.nu))
        lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        mu = E / (2.0 * (1.0 + nu))
        if "E" in values or "nu" in values:
            with rows.access("lame") as lame:
                lame[:, 0], lame[:, 1] = lam, mu
        rho = values.get("density")
        if rho is not None:
            with rows.access("mass", "vol0") as (m, v0):
                m[:, 0] = rho * v0[:, 0]
        else:
            rho = np.full(n, self.density)
        c = np.sqrt((lam + 2.0 * mu) / rho)
        self._c_max = float(rows.comm.tompi4py().allreduce(c.max(initial=0.0), op=_mpi_max()))
        self.set_own_profiles(rows, values)

    def set_own_profiles(self, rows, values):
        """Profiles of a model's own parameters (none here)."""

    def lame(self, rows):
        """(m, 2) rows [lambda, mu]: one per particle if profiled, else one for all."""
        if "lame" in rows.fields and self.profiled & {"E", "nu"}:
            return rows.access("lame")
        return _constant(self._lame1)

    def stress0(self, rows):
        """The initial stress (n, dim^2) added by total-form models, or an empty array."""
        if self.prestress and self.total_form:
            return rows.access("stress0")
        return _constant(np.zeros((0, self.dim * self.dim)))

    def set_initial_stress(self, rows, sigma, szz):
        """Install an initial (e.g. K0) Cauchy stress ``sigma`` (n, dim^2) and the
        out-of-plane ``szz`` (n,)."""
        with rows.access("stress") as s:
            s[:] = sigma
        if self.prestress and self.total_form:
            with rows.access("stress0") as s0:
                s0[:] = sigma
        if rows.has("stress_zz"):
            with rows.access("stress_zz") as z:
                z[:, 0] = szz

    def adopt_grid(self, h):
        """Parameters that depend on the cell size h (the Tresca shear-band scaling)."""

    def initialize(self, particles):
        """Stress consistent with the particles' initial F (and strain fields)."""
        self.update(particles, None, 0.0)

    def adopt(self, particles, missing):
        """Take over a state restored from a checkpoint that lacked the fields ``missing``
        (another material in an earlier stage): the stress stays what it was.  A total-form
        model puts the difference between that stress and its own (from its restored or
        zeroed strain measure) into its initial stress; the out-of-plane stress of a
        plane-strain model starts at its elastic value nu (sigma_xx + sigma_yy)."""
        own = {f for f, _, _ in self.fields()}
        if self.total_form and self.prestress and own & set(missing):
            with particles.access("stress", "stress0") as (s, s0):
                saved = s.copy()
                s0[:] = 0.0
            self.update(particles, None, 0.0)
            with particles.access("stress", "stress0") as (s, s0):
                s0[:] = saved - s
                s[:] = saved
        if "stress_zz" in missing and particles.has("stress_zz") and self.dim == 2:
            with particles.access("stress", "stress_zz") as (s, z), self.lame(particles) as lm:
                nu = lm[:, 0] / (2.0 * (lm[:, 0] + lm[:, 1]))
                z[:, 0] = nu * (s[:, 0] + s[:, 3])

    def describe(self) -> dict:
        d = {"model": self.name, "E": self.E, "nu": self.nu, "density": self.density}
        if self.profiled:
            d["profiles"] = sorted(self.profiled)
        return d


class _constant:
    """A context manager yielding a fixed array (the shape of ``Particles.access``)."""

    def __init__(self, a):
        self.a = a

    def __enter__(self):
        return self.a

    def __exit__(self, *exc):
        return False


@nb.njit(cache=True, inline="always")
def row(a, p):
    """Row p of a per-particle array, or its only row for a constant."""
    return p if a.shape[0] > 1 else 0


def _mpi_max():
    from mpi4py import MPI

    return MPI.MAX
