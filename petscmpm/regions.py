"""Boundary conditions on regions of the grid, beyond whole faces.

    -scene_bc_NAME_region GEOMETRY            (petscmpm.geometry syntax)
    -scene_bc_NAME_kind fixed|fix_x|fix_y|velocity:vx,vy

act on the grid nodes inside the region: ``fixed`` zeroes both velocity components,
``fix_x`` / ``fix_y`` one of them, ``velocity:...`` prescribes the nodal velocity (a moving
plate, a rough footing pushed at a given rate), ``velocity_x:`` / ``velocity_y:`` one
component of it (a smooth footing).  They combine with the face conditions: the grid's
mask is 0 on every constrained component and its ``bc_velocity`` holds the prescribed
values (zero where fixed), which the steppers impose as v_i = bc_velocity_i there.

``-scene_bc_NAME_moving true`` moves the region with its prescribed velocity (a footing's
nodes follow its base: the region at time t is the given one shifted by v (t - t_0)); the
constrained nodes are found again before every step.  Every region reports its reaction,
the force the constraint exerts on the material, R = -sum (f_int + f_ext) over its
constrained node components (the nodal acceleration there is zero for a constant
velocity); ``-scene_reaction_file FILE`` writes time, displacement and R of every region per
step, and the summary has ``regions.NAME.{reaction, displacement}``.
"""

from __future__ import annotations

import re

import numpy as np

from petscmpm import geometry
from petscmpm.errors import UserError
from petscmpm.options import Option

NAME_RE = re.compile(r"scene_bc_([a-z][a-z0-9]*)_(region|kind|moving)$")
KINDS = ("fixed", "fix_x", "fix_y", "velocity:vx,vy", "velocity_x:vx", "velocity_y:vy")
KINDS_3D = ("fixed", "fix_x", "fix_y", "fix_z", "velocity:vx,vy,vz", "velocity_x:vx",
            "velocity_y:vy", "velocity_z:vz")


class RegionBC:
    def __init__(self, name, region, components, velocity, moving=False):
        self.name, self.region = name, region
        self.components = components  # constrained components
        self.velocity = velocity      # prescribed values of those components
        self.moving = moving
        self.offset = np.zeros(region.lo.shape[0])  # displacement of a moving region
        self.nodes = np.zeros(0, dtype=np.int64)    # owned node indices inside, this rank
        self.reaction = np.zeros(region.lo.shape[0])

    def shift(self):
        """The displacement vector (dim) of a moving region's velocity over time 1."""
        v = np.zeros(self.offset.shape[0])
        for c, val in zip(self.components, self.velocity, strict=True):
            v[c] = val
        return v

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
                              "condition: " + "|".join(KINDS)),
                       Option(pre + "moving", "bool", False, "the region moves with its "
                              "prescribed velocity"))
        if not reader.is_set(pre + "region") or not reader.is_set(pre + "kind"):
            missing = "region" if not reader.is_set(pre + "region") else "kind"
            raise UserError(f"option -{pre}{missing}: missing; the boundary condition {name} "
                            "needs both -" + pre + "region and -" + pre + "kind")
        region = geometry.parse(reader.get(pre + "region"), dim, pre + "region")
        kind = reader.get(pre + "kind")
        comps, vel = _parse_kind(kind, dim, pre + "kind")
        moving = reader.get(pre + "moving")
        if moving and not kind.startswith("velocity"):
            raise UserError(f"option -{pre}moving: value 'true' is not allowed with "
                            f"-{pre}kind {kind}; a moving region needs velocity:vx,vy")
        out.append(RegionBC(name, region, comps, vel, moving))
    return out


def _parse_kind(kind, dim, option):
    if kind == "fixed":
        return tuple(range(dim)), (0.0,) * dim
    if kind in ("fix_x", "fix_y", "fix_z") and "xyz".index(kind[-1]) < dim:
        return ("xyz".index(kind[-1]),), (0.0,)
    if kind.startswith("velocity:"):
        try:
            v = tuple(float(s) for s in kind[9:].split(","))
        except ValueError:
            v = ()
        if len(v) == dim and all(np.isfinite(v)):
            return tuple(range(dim)), v
    for c, pre in enumerate(("velocity_x:", "velocity_y:", "velocity_z:")[:dim]):  # smooth
        if kind.startswith(pre):
            try:
                v = float(kind[len(pre):])
            except ValueError:
                break
            if np.isfinite(v):
                return (c,), (v,)
    allowed = "|".join(KINDS if dim == 2 else KINDS_3D if dim == 3 else
                       ("fixed", "fix_x", "velocity:vx", "velocity_x:vx"))
    raise UserError(f"option -{option}: value {kind!r} is not allowed; allowed: {allowed}")


def apply(sim, bcs, time=None):
    """Constrain the owned nodes inside each region (mask 0, prescribed velocity), on top
    of the faces' mask; moving regions are shifted to ``time``.  Collective."""
    if not bcs:
        return
    grid = sim.grid
    X = grid.owned_node_coordinates().reshape(-1, grid.dim)
    mask = grid.bc_mask.reshape(-1, grid.dim)
    vel = grid.bc_velocity.reshape(-1, grid.dim)
    mask[:] = grid.face_mask.reshape(-1, grid.dim)  # in place: the steppers hold views
    vel[:] = 0.0
    hits = np.zeros(len(bcs), dtype=np.int64)
    for k, bc in enumerate(bcs):
        if bc.moving and time is not None:
            t0 = sim.run_state.setdefault(f"region_{bc.name}_t0", time)
            bc.offset = bc.shift() * (time - t0)
        inside = bc.region.contains(X - bc.offset)
        bc.nodes = np.flatnonzero(inside)
        hits[k] = bc.nodes.size
        for c, v in zip(bc.components, bc.velocity, strict=True):
            mask[inside, c] = 0.0
            vel[inside, c] = v
    hits = sim.mpi.allreduce(hits)
    for bc, n in zip(bcs, hits, strict=True):
        if n == 0:
            raise UserError(f"option -scene_bc_{bc.name}_region: value "
                            f"{bc.region.describe()!r} is not allowed; it contains no grid node"
                            + (" (after moving)" if bc.moving else ""))


def reactions(sim, bcs):
    """R of every region from the stepper's last nodal forces (f_int + f_ext).  Collective."""
    forces = getattr(sim.stepper, "node_forces", None)
    if not bcs or forces is None:
        return
    dim = sim.dim
    local = np.zeros((len(bcs), dim))
    for k, bc in enumerate(bcs):
        for c in bc.components:
            local[k, c] = -forces[bc.nodes, c].sum()
    tot = sim.mpi.allreduce(local)
    for k, bc in enumerate(bcs):
        bc.reaction = tot[k]
