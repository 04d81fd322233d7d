"""The fall cone test ``-mpm_case fall_cone`` (seed §3.2; Hazell 2008; Koumoto & Houlsby 2001).

A rigid cone of apex angle alpha (``-cone_angle``, 30 or 60 deg), length L and mass m falls
freely from rest, its tip on the clay surface, into a clay cylinder (a scene body:
``-scene_bodies clay``, ``-body_clay_*``), axisymmetric (``-mpm_geometry axisymmetric``, the
axis r = 0 the grid's xmin face).  The cone is a free rigid body (petscmpm.rigid) moving
along the axis under gravity and the contact force, with Coulomb friction
``-contact_friction`` (a rough cone: a coefficient large enough that the clay sticks while
it is pressed, e.g. 1e3 in options/fall_cone_30.opts).

The penetration depth d is the tip's descent below the surface; the undrained strength the
test infers from the largest depth is (Koumoto & Houlsby 2001, seed eq. 72)

    s_u,calc = K m g / d^2,   K = 1.03 (30 deg, rough), 0.25 (60 deg, rough)

next to the clay model's s_u,ref (``cone.su_model``: Tresca's -body_clay_tresca_* , e.g.
s_u,ref = a (w/100)^-b).  Summary ``cone.{depth_max, depth, velocity, su_calculated,
su_model, ratio, time_of_depth_max}``; the time history (time, position, velocity,
acceleration, force) in ``-cone_history``.
"""

from __future__ import annotations

import math

from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.rigid import RigidBody
from petscmpm.scene import Scene
from petscmpm.walls import CONTACT_FRICTION

CONE_FACTORS = {30.0: 1.03, 60.0: 0.25}  # rough cones (Koumoto & Houlsby 2001)

OPTIONS = (
    Option("cone_angle", "real", 30.0, "fall cone: apex angle [deg]", minimum=0.0,
           maximum=180.0, strict_min=True, strict_max=True),
    Option("cone_mass", "real", 0.1, "fall cone: total mass m [kg]", minimum=0.0,
           strict_min=True),
    Option("cone_length", "real", 0.035, "fall cone: length from tip to base [m]",
           minimum=0.0, strict_min=True),
    Option("cone_factor", "real", math.nan, "fall cone: cone factor K of s_u = K m g / d^2 "
           "(default 1.03 for 30 deg, 0.25 for 60 deg: rough cones)"),
    Option("cone_tip", "real", math.nan, "fall cone: elevation of the tip at the start [m] "
           "(default: the top of the clay)"),
    Option("cone_history", "string", "", "fall cone: CSV of time, position, velocity, "
           "acceleration and contact force per step"),
)


class FallCone(Scene):
    name = "fall_cone"
    dims = (2,)

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.add_prefix("cone_")
        (self.angle, self.mass, self.length, K, tip,
         history) = self.read_options(reader, OPTIONS)
        if math.isnan(K):
            K = CONE_FACTORS.get(self.angle)
            if K is None:
                raise UserError(f"option -cone_factor: missing; give the cone factor K for "
                                f"-cone_angle {self.angle:g} (known: 30 and 60 deg)")
        self.K = K
        from petscmpm.axisymmetry import require

        require(reader, "fall_cone")
        self.clay = self.bodies[0]
        self.surface = float(self.clay.region.hi[1])
        self.tip = self.surface if math.isnan(tip) else tip
        reader.declare(CONTACT_FRICTION)
        r_top = self.length * math.tan(math.radians(0.5 * self.angle))
        z0 = self.tip
        self.cone = RigidBody.make("cone", [(0.0, z0), (r_top, z0 + self.length),
                                            (0.0, z0 + self.length)],
                                   reader.get("contact_friction"), motion="free",
                                   mass=self.mass, history=history,
                                   history_option="cone_history")
        self.rigid.append(self.cone)
        self.depth_max = 0.0
        self.time_max = 0.0

    def boundary_conditions(self):
        """The axis (xmin) a roller, the container's wall and base rough (fixed)."""
        return {"xmin": "roller", "xmax": "fixed", "ymin": "fixed"}

    def depth(self):
        return self.surface - (self.tip + float(self.cone.offset[1]))

    def after_step(self, sim, time):
        super().after_step(sim, time)
        d = self.depth()
        if d > self.depth_max:
            self.depth_max, self.time_max = d, time

    def su_model(self):
        return getattr(self.clay.material, "su_ref", None)

    def state(self):
        return {**super().state(), "cone_depth_max": self.depth_max,
                "cone_time_max": self.time_max}

    def restore_state(self, state):
        super().restore_state(state)
        self.depth_max = float(state.get("cone_depth_max", self.depth_max))
        self.time_max = float(state.get("cone_time_max", self.time_max))

    def summary(self, sim):
        out = super().summary(sim)
        g = -float(sim.assembly.gravity[1])
        d = self.depth_max
        calc = self.K * self.mass * g / d**2 if d > 0 else None
        model = self.su_model()
        out["cone"] = {"angle": self.angle, "mass": self.mass, "factor": self.K,
                       "depth_max": d, "depth": self.depth(),
                       "velocity": float(self.cone.velocity[1]),
                       "su_calculated": calc, "su_model": model,
                       "ratio": calc / model if calc and model else None,
                       "time_of_depth_max": self.time_max}
        return out
