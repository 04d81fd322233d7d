"""The axisymmetric granular column collapse ``-mpm_case collapse`` (3D), against the
run-out scaling of Lube, Huppert, Sparks & Hallworth (J. Fluid Mech. 508, 2004).

A cylinder of radius r0 and height H0 = a r0 (``-collapse_aspect a``) of cohesionless
material released on a horizontal rough base spreads to a deposit of radius r_inf.  The
experiments (dry sand, rice, sugar, salt on a rough base) gave, over 0.5 < a < 20:

    (r_inf - r0) / r0 ~ 1.24 a          a < 1.7
                      ~ 1.6 a^(1/2)     a > 1.7          (Lube et al. 2004, eq. 3.1-3.2)

The case is a scene (its bodies and material from ``-scene_bodies``, ``-body_NAME_*``) whose
first body is the column: the case sets its geometry (``cylinder:0,0,0,H0,r0``) and the grid
box from the aspect ratio, as a quarter model on the symmetry planes x = 0 and y = 0
(rollers), the base z = 0 fixed: a perfectly rough (no-slip) base, so that the basal
friction is the material's own (its friction angle in the first cells: the experiments'
rough base of glued grains plays that role).  The box reaches ``-collapse_margin`` times
the experiments' r_inf and 1.25 H0 + h.

Run-out (summary ``collapse``): r_inf is the largest distance of a particle from the axis
plus its half-width s/2 (s = h/ppc, the lattice spacing; ``runout_radius``), next to the
radius holding 99 % of the mass (``runout_radius_99``, less sensitive to single particles
ahead of the front); ``runout_ratio`` = (r_inf - r0)/r0 and ``runout_ratio_experiment``
the scaling above at this a.  ``kinetic_energy_final`` over the initial potential energy
says whether the deposit is at rest.
"""

from __future__ import annotations

import math

import numpy as np

from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.scene import Scene

OPTIONS = (
    Option("collapse_aspect", "real", 0.5, "collapse: aspect ratio a = H0/r0 of the column",
           minimum=0.0, strict_min=True),
    Option("collapse_radius", "real", 0.1, "collapse: initial radius r0 of the column [m]",
           minimum=0.0, strict_min=True),
    Option("collapse_margin", "real", 1.5, "collapse: the grid's radial extent over the "
           "experiments' deposit radius r_inf (> 1)", minimum=1.0, strict_min=True),
)
MASS_FRACTION = 0.99  # runout_radius_99


def experiment_ratio(a):
    """(r_inf - r0)/r0 of Lube et al. (2004) at aspect ratio a (module doc)."""
    return 1.24 * a if a < 1.7 else 1.6 * math.sqrt(a)


class Collapse(Scene):
    name = "collapse"
    dims = (3,)

    def __init__(self, reader, dim):
        reader.add_prefix("collapse_")
        self.aspect, self.r0, self.margin = self.read_options(reader, OPTIONS)
        self.H0 = self.aspect * self.r0
        db = reader.database
        names = [s for s in db.getString("scene_bodies", "").replace(" ", "").split(",") if s]
        if not names:
            raise UserError("option -scene_bodies: missing; the collapse needs the column's "
                            "body (its material: -body_NAME_material mohr_coulomb, ...)")
        self.column = names[0]
        h = reader.get("mpm_h")
        side = math.ceil(self.margin * self.r0 * (1.0 + experiment_ratio(self.aspect)) / h
                         - 1e-9) * h
        top = (math.ceil(1.25 * self.H0 / h - 1e-9) + 1) * h
        own = {"scene_domain": f"0,0,0,{side!r},{side!r},{top!r}",
               f"body_{self.column}_geometry": f"cylinder:0,0,0,{self.H0!r},{self.r0!r}"}
        placed = []  # set here for the scene to read, and taken out again after
        for key, value in own.items():
            if db.hasName(key) and db.getString(key, "") != value:
                raise UserError(f"option -{key}: value {db.getString(key, '')!r} is not "
                                "allowed with -mpm_case collapse; the case sets it from "
                                "-collapse_aspect, -collapse_radius and -collapse_margin")
            if not db.hasName(key):
                db.setValue(key, value)
                placed.append(key)
        try:
            super().__init__(reader, dim)
        finally:  # the process's options database is left as the user gave it
            for key in placed:
                db.delValue(key)
        self.potential = None

    def boundary_conditions(self):
        """The quarter model's symmetry planes x = 0, y = 0 and the rough base z = 0."""
        return {"xmin": "roller", "ymin": "roller", "zmin": "fixed", "xmax": "free",
                "ymax": "free", "zmax": "free"}

    def after_setup(self, sim):
        super().after_setup(sim)
        if self.potential is None:  # the initial potential energy, m g z of the column
            g = -float(sim.assembly.gravity[-1])
            with sim.particles.access("mass", "X0") as (m, X):
                self.potential = g * sim.mpi.allreduce(float((m[:, 0] * X[:, 2]).sum()))

    def _runout(self, sim):
        """(largest radius + s/2, radius holding 99 % of the mass).  Collective."""
        s = sim.h / sim.ppc
        with sim.particles.access("x", "mass") as (x, m):
            r = np.hypot(x[:, 0], x[:, 1])
            rmax = sim.mpi.allreduce(float(r.max(initial=0.0)), op=_max())
            edges = np.linspace(0.0, rmax + 1e-12, 4097)  # s/100 or finer for the deposit
            hist = sim.mpi.allreduce(np.histogram(r, bins=edges, weights=m[:, 0])[0])
        cum = np.cumsum(hist) / max(hist.sum(), 1e-300)
        k = int(np.searchsorted(cum, MASS_FRACTION))
        return rmax + 0.5 * s, float(edges[min(k + 1, len(edges) - 1)])

    def summary(self, sim):
        out = super().summary(sim)
        rinf, r99 = self._runout(sim)
        ke = sim.energies()["kinetic"]
        out["collapse"] = {
            "aspect": self.aspect, "radius": self.r0, "height": self.H0,
            "runout_radius": rinf, "runout_radius_99": r99,
            "runout_ratio": (rinf - self.r0) / self.r0,
            "runout_ratio_99": (r99 - self.r0) / self.r0,
            "runout_ratio_experiment": experiment_ratio(self.aspect),
            "regime": "a < 1.7: 1.24 a" if self.aspect < 1.7 else "a > 1.7: 1.6 a^(1/2)",
            "kinetic_energy_final": ke,
            "kinetic_over_potential": ke / self.potential if self.potential else None}
        return out


def _max():
    from mpi4py import MPI

    return MPI.MAX
