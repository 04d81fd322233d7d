"""The quickness test ``-mpm_case quickness`` (Thakur & Degago 2012; seed §3.3).

A cylinder of remoulded sensitive clay, H0 x D0 (``-quickness_height``, the clay body's
radius), stands in a rigid mould that is lifted at ``-quickness_lift_speed`` (0.06 m/s: the
mould clears H0 = 120 mm in 2 s); the clay slumps under its own weight on a rough ground
(the grid's bottom face, ``-mpm_bc_ymin``).  Axisymmetric (``-mpm_geometry axisymmetric``);
the clay is a scene body (``-scene_bodies clay``, Tresca with s_u = a (w/100)^-b); the
mould is a prescribed rigid body (petscmpm.rigid), a wall of thickness
``-quickness_wall`` around the clay, in Coulomb contact (``-contact_friction``).

Results at the end (seed eq. 74):
    Q = (H0 - Hf) / H0        Hf the final height of the clay on the axis (the highest
                              particle within one cell of r = 0, plus half a particle);
    runout = R_f - R0          R_f the largest particle radius (plus half a particle).
Summary ``quickness.{Q, runout, final_height, final_radius}``.
"""

from __future__ import annotations

import numpy as np

from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.rigid import RigidBody
from petscmpm.scene import Scene
from petscmpm.walls import CONTACT_FRICTION

OPTIONS = (
    Option("quickness_lift_speed", "real", 0.06, "quickness: speed of the mould going up "
           "[m/s]", minimum=0.0, strict_min=True),
    Option("quickness_wall", "real", 0.02, "quickness: thickness of the mould's wall [m] "
           "(2 h or more: in a thinner one a node's nearest face can be the far one)",
           minimum=0.0, strict_min=True),
    Option("quickness_mould_height", "real", 0.0, "quickness: height of the mould [m] "
           "(0: 1.5 times the clay's)", minimum=0.0),
)


class Quickness(Scene):
    name = "quickness"
    dims = (2,)

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.add_prefix("quickness_")
        self.speed, self.wall, mould_h = self.read_options(reader, OPTIONS)
        from petscmpm.axisymmetry import require

        require(reader, "quickness")
        self.clay = self.bodies[0]
        lo, hi = self.clay.region.lo, self.clay.region.hi
        if lo[0] != 0.0:
            raise UserError(f"option -body_{self.clay.name}_geometry: the clay cylinder must "
                            "start on the axis (r = 0)")
        self.R0, self.z0, self.H0 = float(hi[0]), float(lo[1]), float(hi[1] - lo[1])
        top = self.z0 + (mould_h or 1.5 * self.H0)
        reader.declare(CONTACT_FRICTION)
        r0, r1 = self.R0, self.R0 + self.wall
        self.mould = RigidBody.make("mould", [(r0, self.z0), (r1, self.z0), (r1, top),
                                              (r0, top)], reader.get("contact_friction"),
                                    motion="prescribed", velocity=(0.0, self.speed))
        self.rigid.append(self.mould)

    def results(self, sim):
        """(final height on the axis, final radius): the clay's extent at the end."""
        sp = sim.h / self.clay.ppc
        r0, r1 = sim.particles.body_range(self.clay.index)
        with sim.particles.access("x") as x:
            xc = x[r0:r1]
            near = xc[:, 0] < sim.h
            ztop = float(xc[near, 1].max(initial=-np.inf))
            rmax = float(xc[:, 0].max(initial=-np.inf))
        ztop = sim.mpi.allreduce(ztop, op=_max())
        rmax = sim.mpi.allreduce(rmax, op=_max())
        return ztop + 0.5 * sp - self.z0, rmax + 0.5 * sp

    def summary(self, sim):
        out = super().summary(sim)
        Hf, Rf = self.results(sim)
        out["quickness"] = {"Q": (self.H0 - Hf) / self.H0, "runout": Rf - self.R0,
                            "final_height": Hf, "final_radius": Rf, "H0": self.H0,
                            "R0": self.R0, "su_ref": getattr(self.clay.material, "su_ref",
                                                             None)}
        return out


def _max():
    from mpi4py import MPI

    return MPI.MAX
