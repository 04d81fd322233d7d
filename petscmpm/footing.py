"""The strip footing case ``-mpm_case footing``: a scene with a rigid footing pressed in.

A rigid strip footing of width B on the soil surface, pushed down at a constant velocity,
plane strain, half model: the symmetry plane is the grid's x_min face (a roller), the
footing occupies x in [x_min, x_min + B/2].  The soil and any other body come from the
scene's options (``-scene_bodies``, ``-body_NAME_*``); the footing is the grid nodes of the
row nearest its base (within h/2), a moving region boundary condition (``petscmpm.regions``):

    smooth: v_y = -v on those nodes, v_x free;     rough: v = (0, -v).

Width.  Each footing node carries a tributary width h (h/2 for the one on the symmetry
plane), so the footing is the nodes x_i <= x_min + B/2 - h/2 and B/(2h) must be an integer
plus one half: then the nodes' tributary widths add up to B/2 exactly.  (Taking the nodes up
to x = B/2 loads B/2 + h/2, 6 % too wide at B/h = 16.)

Pressure.  q = 2 |R_y| / B, R the reaction of the footing's nodes on the half model.  The
load-settlement curve (settlement/B, q) goes to the summary (``footing.pressure_curve``) and
to ``-footing_curve_file``; the limit pressure ``footing.limit_pressure`` is the mean q over
``-footing_plateau`` (settlement/B in [0.10, 0.15] by default), next to the closed form for a
weightless soil without surcharge (``footing.analytic_pressure``):

    Tresca (Prandtl 1920):          q_u = (2 + pi) s_u
    Mohr-Coulomb (Prandtl, Reissner 1924):
        q_u = c N_c,  N_c = (N_q - 1) cot(phi),  N_q = e^(pi tan phi) tan^2(45 deg + phi/2)

(the closed form holds for associated flow; non-associated flow gives less).

Only the base row: prescribing the nodes above the base too (a footing with a rough side)
drags the heave beside the footing down through the half cell of support outside it, and
raised q by 4.6 % at B/h = 15 in the explicit Tresca run.
"""

from __future__ import annotations

import math
import os

import numpy as np

from petscmpm import geometry, regions
from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.scene import Scene

OPTIONS = (
    Option("footing_width", "real", 1.0, "footing: width B of the whole footing [m] (the half "
           "model carries B/2; B/(2h) must be an integer + 1/2)", minimum=0.0,
           strict_min=True),
    Option("footing_interface", "choice", "smooth", "footing: smooth (v_x free under the "
           "base) or rough (v_x = 0)", choices=("smooth", "rough")),
    Option("footing_velocity", "real", 0.05, "footing: downward velocity [m/s] (settlement "
           "rate; the implicit stepper's settlement per load step is velocity x dt)",
           minimum=0.0, strict_min=True),
    Option("footing_base", "real", math.nan, "footing: elevation of the base at the start "
           "[m] (default: the top of the bodies; it must be a grid node row)"),
    Option("footing_soil", "string", "", "footing: body whose material gives the closed-form "
           "pressure (default: the first body)"),
    Option("footing_plateau", "reals", (0.10, 0.15), "footing: settlement/B window of the "
           "limit pressure"),
    Option("footing_curve_file", "string", "", "footing: CSV of settlement, settlement/B and "
           "pressure per step"),
)


def analytic_pressure(material):
    """Closed-form limit pressure of a strip footing on a weightless soil (module doc), or
    None for a material without one."""
    name = type(material).__name__
    if name == "Tresca":
        return (2.0 + math.pi) * material.su_ref
    if name == "MohrCoulomb":
        phi = math.radians(material.phi)
        if phi == 0.0:
            return (2.0 + math.pi) * material.c
        nq = math.exp(math.pi * math.tan(phi)) * math.tan(math.pi / 4 + phi / 2) ** 2
        return material.c * (nq - 1.0) / math.tan(phi)
    return None


class Footing(Scene):
    name = "footing"
    dims = (2,)

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.add_prefix("footing_")
        (self.width, self.interface, self.velocity, base, soil, self.plateau,
         self.curve_file) = self.read_options(reader, OPTIONS)
        if len(self.plateau) != 2 or not 0.0 <= self.plateau[0] < self.plateau[1]:
            raise UserError("option -footing_plateau: value "
                            f"{','.join(f'{v:g}' for v in self.plateau)!r} is not allowed; "
                            "give two settlement/B values s0,s1 with 0 <= s0 < s1")
        if not self.bodies:
            raise UserError("option -scene_bodies: missing; a footing needs a soil body")
        names = [b.name for b in self.bodies]
        if soil and soil not in names:
            raise UserError(f"option -footing_soil: value {soil!r} is not allowed; bodies: "
                            + ",".join(names))
        self.soil = next(b for b in self.bodies if b.name == (soil or names[0]))
        top = max(float(b.region.hi[1]) for b in self.bodies)
        self.base = top if math.isnan(base) else base
        if not self.lo[1] < self.base < self.hi[1]:
            raise UserError(f"option -footing_base: value {self.base:g} is not allowed; it "
                            f"must lie inside the domain ({self.lo[1]:g}, {self.hi[1]:g})")
        comps, vel = ((1,), (-self.velocity,)) if self.interface == "smooth" else \
            ((0, 1), (0.0, -self.velocity))
        # the region is set once the grid spacing is known (after_setup)
        # the total-Lagrangian implicit frame works on the reference grid: the base's nodes
        # stay the same ones; every other run finds the row under the moving base each step
        db = reader.database  # the stepper declares and checks these later
        total = db.getString("mpm_stepper", "explicit") == "implicit" and \
            db.getString("mpm_implicit_frame", "updated") == "total"
        self.bc = regions.RegionBC("footing", geometry.Box(self.lo, self.hi), comps, vel,
                                   moving=not total)
        self.region_bcs.append(self.bc)
        self._moving = self._moving or not total
        self.settlement, self.pressure = [], []
        self.analytic = None
        if not self.soil.profiles:
            self.analytic = analytic_pressure(self.soil.material)

    def boundary_conditions(self):
        """Half model: the symmetry plane x_min and the far side are rollers, the base fixed."""
        return {"xmin": "roller", "xmax": "roller", "ymin": "fixed", "ymax": "free"}

    def _footing_box(self, h):
        """The footing's nodes (module doc: tributary width) in the row nearest its base."""
        half = 0.5 * self.width
        k = half / h - 0.5
        if abs(k - round(k)) > 1e-6 or round(k) < 0:
            near = [self.width / (2 * n + 1) for n in range(max(int(k), 1), int(k) + 3)]
            raise UserError(f"option -footing_width: value {self.width:g} is not allowed with "
                            f"-mpm_h {h:g}; B/(2h) must be an integer + 1/2 (each footing node "
                            "carries a width h), e.g. -mpm_h "
                            + " or ".join(f"{v:.6g}" for v in near))
        row = (self.base - self.lo[1]) / h
        if abs(row - round(row)) > 1e-6:
            raise UserError(f"option -footing_base: value {self.base:g} is not allowed with "
                            f"-mpm_h {h:g}; the base must lie on a grid node row "
                            f"(y0 + k h, y0 = {self.lo[1]:g})")
        lo = (self.lo[0] - 0.25 * h, self.base - 0.5 * h)
        hi = (self.lo[0] + half - 0.25 * h, self.base + 0.5 * h)
        return geometry.Box(lo, hi)

    def after_setup(self, sim):
        sim.check_paths({"footing_curve_file": self.curve_file})
        self.bc.region = self._footing_box(sim.h)
        self.t0 = sim.run_state.setdefault("footing_t0", sim.time)
        if np.any(np.asarray(sim.assembly.gravity) != 0.0):
            self.analytic = None  # the closed forms are for a weightless soil
        super().after_setup(sim)
        if sim.continuing and self.curve_file and os.path.exists(self.curve_file):
            old = np.loadtxt(self.curve_file, delimiter=",", skiprows=1, ndmin=2)
            self.settlement, self.pressure = list(old[:, 1]), list(old[:, 3])
        elif self.curve_file and sim.mpi.rank == 0:
            with open(self.curve_file, "w") as fh:
                fh.write("time,settlement,settlement_over_B,pressure\n")

    def after_step(self, sim, time):
        super().after_step(sim, time)
        s = self.velocity * (time - self.t0)
        q = 2.0 * abs(float(self.bc.reaction[1])) / self.width  # half model
        self.settlement.append(s)
        self.pressure.append(q)
        if self.curve_file and sim.mpi.rank == 0:
            with open(self.curve_file, "a") as fh:
                fh.write(f"{time!r},{s!r},{s / self.width!r},{q!r}\n")

    def limit_pressure(self):
        """Mean pressure over the plateau window, or None when the run stopped before it."""
        s = np.asarray(self.settlement) / self.width
        q = np.asarray(self.pressure)
        inside = (s >= self.plateau[0]) & (s <= self.plateau[1])
        if not inside.any() or s.max() < self.plateau[1] * (1 - 1e-9):
            return None
        return float(q[inside].mean())

    def summary(self, sim):
        out = super().summary(sim)
        s = np.asarray(self.settlement) / self.width
        keep = np.unique(np.linspace(0, len(s) - 1, min(len(s), 101)).round().astype(int)) \
            if len(s) else np.zeros(0, dtype=int)
        ql = self.limit_pressure()
        out["footing"] = {
            "width": self.width, "interface": self.interface, "velocity": self.velocity,
            "base": self.base, "soil": self.soil.name,
            "pressure_curve": [[float(s[i]), float(self.pressure[i])] for i in keep],
            "plateau": list(self.plateau), "limit_pressure": ql,
            "analytic_pressure": self.analytic,
            "ratio": None if ql is None or not self.analytic else ql / self.analytic}
        return out
