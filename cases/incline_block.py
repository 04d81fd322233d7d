"""An elastic block on a rigid plane inclined by theta: Coulomb friction verified.

The plane is the grid's bottom face, a frictional wall (``friction:MU`` with MU from
``-contact_friction``, petscmpm.walls), or with ``-incline_plane rigid`` a rigid body at
rest filling the grid below the block (petscmpm.rigid); gravity is tilted instead of the plane,
g = g (sin theta, -cos theta), so the block slides along +x.  A rigid block would
accelerate at

    a = g (sin theta - mu cos theta)   when tan theta > mu,   else 0 (it sticks),

and friction would dissipate D = mu m g cos theta s over the slip s.  Measured from the
centre-of-mass velocity v(t) (mass-weighted over the particles, after every step):
``errors.acceleration_rel`` = |a_fit - a| / max(a, g 1e-3) with a_fit the least-squares
slope of v(t) over t >= ``-incline_fit_start``; ``errors.drift_m`` = |x_c(T) - x_c(t_0)|,
the centre's travel after ``-incline_fit_start`` (gravity is ramped up over
``-incline_gravity_ramp``: a sudden load makes the block ring off the plane, and while it
is off there is no friction; the static elastic shear of the block,
rho g sin theta h_b^2 / (3 G) for a long block, is reached before; it is 5e-8 m for the
defaults); ``errors.friction_work_rel`` = |D - mu m g cos theta s| / (mu m g cos theta s)
with D the frictional dissipation of the wall and s the centre's slip.
"""

from __future__ import annotations

import math

import numpy as np

from petscmpm.case import Case
from petscmpm.options import Option
from petscmpm.walls import CONTACT_FRICTION

OPTIONS = (
    Option("incline_angle", "real", 30.0, "inclination theta of the plane [deg]",
           minimum=0.0, maximum=90.0, strict_max=True),
    Option("incline_g", "real", 9.81, "gravitational acceleration g [m/s^2]", minimum=0.0),
    Option("incline_block", "reals", (0.4, 0.1), "block length and height [m]"),
    Option("incline_start", "real", 0.1, "x of the block's rear face [m]", minimum=0.0),
    Option("incline_length", "real", 1.0, "length of the grid along the plane [m]",
           minimum=0.0, strict_min=True),
    Option("incline_fit_start", "real", 0.1, "start of the acceleration fit and of the "
           "drift [s]", minimum=0.0),
    Option("incline_plane", "choice", "wall", "the plane: the grid's bottom face as a "
           "frictional wall (petscmpm.walls) or a rigid body below the block "
           "(petscmpm.rigid)", choices=("wall", "rigid")),
    Option("incline_gravity_ramp", "real", 0.05, "gravity grows linearly over this time "
           "[s] (a sudden load rings the block off the plane: contact without friction)",
           minimum=0.0),
)


class InclineBlock(Case):
    name = "incline_block"
    prefix = "incline_"
    shape_options = ("incline_block", "incline_start", "incline_length")
    dims = (2,)
    default_material = "linear_elastic"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        (self.theta, self.g, block, self.x0, self.length, self.t_fit, self.plane,
         self.ramp) = self.read_options(reader, OPTIONS)
        self._gravity0 = None
        reader.declare(CONTACT_FRICTION)
        self.mu = reader.get("contact_friction")
        self.lb, self.hb = block
        self.history = []  # (t, x_c, v_c)

    def domain(self):
        below = self.hb if self.plane == "rigid" else 0.0
        return (0.0, -below), (self.length, 2.0 * self.hb)

    def boundary_conditions(self):
        return {"ymin": f"friction:{self.mu!r}"} if self.plane == "wall" else {}

    def rigid_bodies(self):
        if self.plane == "wall":
            return []
        from petscmpm.rigid import RigidBody

        L = self.length
        return [RigidBody.at_rest("plane", [(-L, -2 * self.hb), (2 * L, -2 * self.hb),
                                            (2 * L, 0.0), (-L, 0.0)], self.mu)]

    def gravity(self):
        th = math.radians(self.theta)
        return (self.g * math.sin(th), -self.g * math.cos(th))

    def region(self):
        return lambda X: ((X[:, 0] >= self.x0) & (X[:, 0] <= self.x0 + self.lb)
                          & (X[:, 1] >= 0.0) & (X[:, 1] <= self.hb))

    def before_step(self, sim, time):
        if self.ramp > 0:  # g(t) = g min(t / T_ramp, 1) at the step's start
            if self._gravity0 is None:
                self._gravity0 = sim.assembly.gravity.copy()
            sim.assembly.gravity = self._gravity0 * min(time / self.ramp, 1.0)

    def initialize(self, sim):
        self.history = [(0.0, *self._centre(sim))]

    def _centre(self, sim):
        with sim.particles.access("mass", "x", "v") as (m, x, v):
            s = np.array([m[:, 0].sum(), (m[:, 0] * x[:, 0]).sum(), (m[:, 0] * v[:, 0]).sum()])
        s = sim.mpi.allreduce(s)
        self.mass = s[0]
        return s[1] / s[0], s[2] / s[0]

    def after_step(self, sim, time):
        self.history.append((time, *self._centre(sim)))

    def exact_acceleration(self):
        th = math.radians(self.theta)
        return max(self.g * (math.sin(th) - self.mu * math.cos(th)), 0.0)

    def _fit(self):
        h = np.array(self.history)
        sel = h[:, 0] >= self.t_fit
        t, xc, vc = h[sel, 0], h[sel, 1], h[sel, 2]
        a = float(np.polyfit(t, vc, 1)[0]) if t.size > 2 else float("nan")
        return a, float(abs(xc[-1] - xc[0])) if t.size else float("nan"), h

    def errors(self, sim, time):
        a_fit, drift, h = self._fit()
        a = self.exact_acceleration()
        out = {"acceleration_rel": abs(a_fit - a) / (max(a, 1e-3 * self.g) or 1.0)}
        if a == 0.0:
            out["drift_m"] = drift
        e = sim.energies()
        slip = float(h[-1, 1] - h[0, 1])
        work = self.mu * self.mass * self.g * math.cos(math.radians(self.theta)) * slip
        if work > 0.0 and a > 0.0:  # sliding (a stuck block's slip is its elastic shear)
            out["friction_work_rel"] = float(abs(e["friction_dissipation"] - work) / work)
        return out

    def summary(self, sim):
        a_fit, drift, h = self._fit()
        return {"incline": {"angle": self.theta, "friction": self.mu,
                            "acceleration": a_fit,
                            "acceleration_exact": self.exact_acceleration(),
                            "slip_m": float(h[-1, 1] - h[0, 1]), "drift_m": drift,
                            "velocity": float(h[-1, 2])}}
