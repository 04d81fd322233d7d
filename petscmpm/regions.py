"""Boundary conditions on regions of the grid, beyond whole faces.

    -scene_bc_NAME_region GEOMETRY            (petscmpm.geometry syntax)
    -scene_bc_NAME_kind fixed|fix_x|fix_y|velocity:vx,vy

act on the grid nodes inside the region: ``fixed`` zeroes both velocity components,
``fix_x`` / ``fix_y`` one of them, ``velocity:...`` prescribes the nodal velocity (a moving
plate, a footing pushed at a given rate).  They combine with the face conditions: the grid's
mask is 0 on every constrained component and its ``bc_velocity`` holds the prescribed
values (zero where fixed), which the steppers impose as v_i = bc_velocity_i there.
"""

from __future__ import annotations

import re

import numpy as np

from petscmpm import geometry
from petscmpm.errors import UserError
from petscmpm.options import Option

NAME_RE = re.compile(r"scene_bc_([a-z][a-z0-9]*)_(region|kind)$")
KINDS = ("fixed", "fix_x", "fix_y", "velocity:vx,vy")


class RegionBC:
    def __init__(self, name, region, components, velocity):
        self.name, self.region = name, region
        self.components = components  # constrained components
        self.velocity = velocity      # prescribed values of those components

    def describe(self):
        return {"region": self.region.describe(), "components": list(self.components),
                "velocity": list(self.velocity)}


def read_region_bcs(reader, dim):
    """Every -scene_bc_NAME_region with its -scene_bc_NAME_kind, in name order."""
    names = set()
    for opt in reader.database.getAll():
        if opt.startswith("scene_bc_"):
            m = NAME_RE.match(opt)
            if not m:
                raise UserError(f"option -{opt}: unknown option; a region boundary condition "
                                "is -scene_bc_NAME_region GEOMETRY with -scene_bc_NAME_kind "
                                + "|".join(KINDS) + " (NAME [a-z][a-z0-9]*)")
            names.add(m.group(1))
    out = []
    for name in sorted(names):
        pre = f"scene_bc_{name}_"
        reader.declare(Option(pre + "region", "string", "", "region of a boundary condition"),
                       Option(pre + "kind", "string", "", "kind of a region boundary "
                              "condition: " + "|".join(KINDS)))
        if not reader.is_set(pre + "region") or not reader.is_set(pre + "kind"):
            missing = "region" if not reader.is_set(pre + "region") else "kind"
            raise UserError(f"option -{pre}{missing}: missing; the boundary condition {name} "
                            "needs both -" + pre + "region and -" + pre + "kind")
        region = geometry.parse(reader.get(pre + "region"), dim, pre + "region")
        kind = reader.get(pre + "kind")
        out.append(RegionBC(name, region, *_parse_kind(kind, dim, pre + "kind")))
    return out


def _parse_kind(kind, dim, option):
    if kind == "fixed":
        return tuple(range(dim)), (0.0,) * dim
    if kind in ("fix_x", "fix_y") and "xy".index(kind[-1]) < dim:
        return ("xy".index(kind[-1]),), (0.0,)
    if kind.startswith("velocity:"):
        try:
            v = tuple(float(s) for s in kind[9:].split(","))
        except ValueError:
            v = ()
        if len(v) == dim and all(np.isfinite(v)):
            return tuple(range(dim)), v
    allowed = "|".join(KINDS[: 2 + dim]).replace("vx,vy", "vx,vy"[: 2 * dim - 1])
    raise UserError(f"option -{option}: value {kind!r} is not allowed; allowed: {allowed}")


def apply(sim, bcs):
    """Constrain the owned nodes inside each region (mask 0, prescribed velocity)."""
    if not bcs:
        return
    grid = sim.grid
    X = grid.owned_node_coordinates().reshape(-1, grid.dim)
    mask = grid.bc_mask.reshape(-1, grid.dim)
    vel = grid.bc_velocity.reshape(-1, grid.dim)
    hits = np.zeros(len(bcs), dtype=np.int64)
    for k, bc in enumerate(bcs):
        inside = bc.region.contains(X)
        hits[k] = np.count_nonzero(inside)
        for c, v in zip(bc.components, bc.velocity, strict=True):
            mask[inside, c] = 0.0
            vel[inside, c] = v
    hits = sim.mpi.allreduce(hits)
    for bc, n in zip(bcs, hits, strict=True):
        if n == 0:
            raise UserError(f"option -scene_bc_{bc.name}_region: value "
                            f"{bc.region.describe()!r} is not allowed; it contains no grid node")
