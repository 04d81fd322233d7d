"""Excavation: the particles inside a region are removed at a given time.

``-scene_excavation GEOMETRY`` (petscmpm.geometry syntax) with ``-scene_excavation_time T``
(default: the start of the stage whose options set it).  The removal happens before the
first step whose start time reaches T (at set-up when T is the start), once; the summary
reports ``excavation.particles`` and ``excavation.mass``.  Nothing else changes: the
remaining particles keep their state, and the next P2G simply no longer sees the removed.
"""

from __future__ import annotations

import numpy as np

from petscmpm import geometry
from petscmpm.errors import UserError


class Excavation:
    def __init__(self, region=None, time=-1.0, spec=""):
        self.region, self.time, self.spec = region, time, spec
        self.done = False
        self.removed = 0
        self.mass = 0.0

    @classmethod
    def read(cls, reader, dim, lo, hi):
        spec = reader.get("scene_excavation") if reader.is_set("scene_excavation") else ""
        if not spec:
            if reader.is_set("scene_excavation_time"):
                reader.get("scene_excavation_time")
                raise UserError("option -scene_excavation_time: not used by this run "
                                "(no -scene_excavation region)")
            return cls()
        region = geometry.parse(spec, dim, "scene_excavation")
        if np.any(region.hi < lo) or np.any(region.lo > hi):
            box = ",".join(f"{v:g}" for v in (*lo, *hi))
            raise UserError(f"option -scene_excavation: value {spec!r} is not allowed; the "
                            f"region lies outside the grid box {box} (-scene_domain)")
        return cls(region, reader.get("scene_excavation_time"), spec)

    def maybe_apply(self, sim, time):
        """Remove the particles inside the region if it is due (collective)."""
        if self.region is None or self.done:
            return
        if self.time >= 0 and time < self.time * (1 - 1e-12):
            return
        parts = sim.particles
        with parts.access("x", "mass") as (x, m):
            rows = np.flatnonzero(self.region.contains(x))
            mass = float(m[rows, 0].sum())
        parts.remove(rows)
        n, mass = sim.mpi.allreduce(np.array([rows.size, mass]))
        self.removed, self.mass, self.done = int(n), float(mass), True
        if self.removed == 0:
            raise UserError(f"option -scene_excavation: value {self.spec!r} is not allowed; "
                            "it contains no particle")
        sim.log(f"petscmpm: excavation at t = {time:.6g} s removed {self.removed} particles "
                f"({self.mass:.6g} {'kg/m' if sim.dim == 2 else 'kg/m^2'})")

    def summary(self):
        return {"particles": self.removed, "mass": self.mass, "done": self.done,
                "region": self.spec}
