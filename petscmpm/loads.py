"""Surface tractions of a scene: a pressure or shear on part of a horizontal surface.

    -scene_load_NAME_region GEOMETRY       the loaded nodes (petscmpm.geometry syntax)
    -scene_load_NAME_traction tx,ty        traction [Pa] (compression on a top surface:
                                           ty < 0)
    -scene_load_NAME_ramp T                reach it linearly over T [s] (0 = at once, a
                                           sudden load)

The traction acts on the strip x in [x0, x1] of the region's bounding box and goes to the
grid nodes inside the region as external forces (2D, per unit thickness): node i takes
f_i = t |[x_i - h/2, x_i + h/2] ∩ [x0, x1]|, its tributary share of the strip, so the
nodal forces add up to t (x1 - x0) exactly.  The region should hold one row of nodes on
the loaded surface.  Both steppers see the loads through the shared residual assembly
(``ResidualAssembly.nodal_load``); the implicit quasi-static stepper takes them at the
pseudo-time of the load step.
"""

from __future__ import annotations

import re

import numpy as np

from petscmpm import geometry
from petscmpm.errors import UserError
from petscmpm.options import Option

NAME_RE = re.compile(r"scene_load_([a-z][a-z0-9]*)_(region|traction|ramp)$")


class SurfaceLoad:
    def __init__(self, name, region, traction, ramp):
        self.name, self.region, self.traction, self.ramp = name, region, traction, ramp

    def factor(self, time):
        """Load factor at ``time``: min(t / T, 1), or 1 for a sudden load."""
        return 1.0 if self.ramp <= 0.0 else min(max(time, 0.0) / self.ramp, 1.0)

    def describe(self):
        return {"region": self.region.describe(), "traction": list(self.traction),
                "ramp": self.ramp}


def read_loads(reader, dim):
    """Every -scene_load_NAME_region with its traction, in name order."""
    names = set()
    for opt in reader.database.getAll():
        if opt.startswith("scene_load_"):
            m = NAME_RE.match(opt)
            if not m:
                raise UserError(f"option -{opt}: unknown option; a surface load is "
                                "-scene_load_NAME_region GEOMETRY with -scene_load_NAME_traction "
                                "tx,ty [and -scene_load_NAME_ramp T] (NAME [a-z][a-z0-9]*)")
            names.add(m.group(1))
    if names and dim != 2:
        raise UserError(f"option -scene_load_{sorted(names)[0]}_region: surface loads need "
                        "-mpm_dim 2")
    out = []
    for name in sorted(names):
        pre = f"scene_load_{name}_"
        reader.declare(Option(pre + "region", "string", "", "region of a surface load"),
                       Option(pre + "traction", "reals", (), "surface load traction tx,ty "
                              "[Pa]"),
                       Option(pre + "ramp", "real", 0.0, "surface load: ramp time [s] (0 = "
                              "at once)", minimum=0.0))
        for what in ("region", "traction"):
            if not reader.is_set(pre + what):
                raise UserError(f"option -{pre}{what}: missing; the surface load {name} needs "
                                f"-{pre}region and -{pre}traction")
        region = geometry.parse(reader.get(pre + "region"), dim, pre + "region")
        t = reader.get(pre + "traction")
        if len(t) != dim or not np.all(np.isfinite(t)):
            raise UserError(f"option -{pre}traction: value {','.join(f'{v:g}' for v in t)!r} "
                            "is not allowed; give tx,ty [Pa]")
        out.append(SurfaceLoad(name, region, np.array(t, float), reader.get(pre + "ramp")))
    return out


class NodalLoads:
    """The loads' nodal forces: each load's pattern at full traction, found once, scaled by
    its factor at the time asked."""

    def __init__(self, loads):
        self.loads = loads
        self.patterns = None

    def at(self, sim, time):
        """(owned nodes, dim) external forces at ``time``, or None without loads."""
        if not self.loads:
            return None
        if self.patterns is None:
            self.patterns = unit_patterns(sim, self.loads)
        return sum(ld.factor(time) * p for ld, p in zip(self.loads, self.patterns,
                                                       strict=True))


def unit_patterns(sim, loads):
    """Per load, the (owned nodes, dim) nodal forces at full traction.  Collective (a load
    that reaches no node is an error)."""
    grid = sim.grid
    X = grid.owned_node_coordinates().reshape(-1, grid.dim)
    h = grid.h
    out = []
    hits = np.zeros(len(loads), dtype=np.int64)
    for k, ld in enumerate(loads):
        f = np.zeros_like(X)
        inside = ld.region.contains(X)
        x0, x1 = ld.region.lo[0], ld.region.hi[0]
        xi = X[inside, 0]
        width = np.clip(np.minimum(xi + h / 2, x1) - np.maximum(xi - h / 2, x0), 0.0, None)
        f[inside] = width[:, None] * ld.traction[None, :]
        hits[k] = int(inside.sum())
        out.append(f)
    hits = sim.mpi.allreduce(hits)
    for ld, n in zip(loads, hits, strict=True):
        if n == 0:
            raise UserError(f"option -scene_load_{ld.name}_region: value "
                            f"{ld.region.describe()!r} is not allowed; it contains no grid node")
    return out
