"""Bodies of a scene: their options, seeding, initial velocity, profiles and summaries.

Body NAME's options all carry the prefix ``-body_NAME_``: ``geometry`` (``petscmpm.geometry``
syntax), ``material`` and that material's own parameters without ``mpm_``
(``-body_clay_E``, ``-body_clay_tresca_su``), ``ppc``, ``seed lattice|elements``, ``overlay``,
``velocity``, ``k0`` and ``profile_PARAM`` (piecewise linear in elevation).

Seeding: the lattice of the grid cells (k^dim points at (i + 1/2)/k of each cell) clipped to
the geometry, so a polygon and a mesh of it give the same particles; or, with ``seed
elements``, k^2 points per cell of the body's mesh.  A later body removes the earlier
(non-overlay) particles inside its geometry; an overlay only adds.  Particle ids are
rank-independent: ``block + cell * k^dim + sub`` on the lattice (block 0 for the bodies
seeded at -mpm_ppc, the same ids a one-body case gives), ``block + element point`` else.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from petscmpm import geometry
from petscmpm.errors import OptionError, UserError
from petscmpm.options import Option, PrefixedReader, parse_value
from petscmpm.particles import lattice_points

NAME_RE = re.compile(r"[a-z][a-z0-9]*$")


def body_options(prefix, ppc_default, registry_materials):
    """The options every body has, under ``prefix`` (``body_NAME_``)."""
    return (
        Option(prefix + "geometry", "string", "", "body: region box:|polygon:|disk:|"
               "annulus:|mesh:FILE (required)"),
        Option(prefix + "material", "choice", "linear_elastic", "body: constitutive model "
               "(its parameters follow as -body_NAME_<option without mpm_>)",
               choices=registry_materials),
        Option(prefix + "ppc", "int", ppc_default, "body: particles per cell per direction "
               "(default -mpm_ppc)", minimum=1, maximum=8),
        Option(prefix + "seed", "choice", "lattice", "body: particles on the grid-cell "
               "lattice clipped to the geometry, or at ppc^2 points per cell of its mesh",
               choices=("lattice", "elements")),
        Option(prefix + "overlay", "bool", False, "body: add the particles without removing "
               "those of earlier bodies (e.g. water points over soil)"),
        Option(prefix + "velocity", "reals", (), "body: initial velocity vx[,vy] [m/s]"),
        Option(prefix + "rigid", "bool", False, "body: rigid (its geometry is its shape, no "
               "particles; petscmpm.rigid: -body_NAME_motion, ...)"),
        Option(prefix + "k0", "real", -1.0, "body: earth pressure coefficient at rest "
               "sigma_h / sigma_v for -scene_initial_stress k0 (default nu / (1 - nu))",
               minimum=0.0),
    )


@dataclass
class Body:
    name: str
    index: int
    region: object
    material: object
    ppc: int
    seed_mode: str
    overlay: bool
    velocity: tuple
    k0: float
    profiles: dict = field(default_factory=dict)  # parameter -> (z (m,), v (m,))

    @property
    def prefix(self):
        return f"body_{self.name}_"


def read_bodies(reader, dim, names_text, lo, hi, rigid=None):
    """The deformable bodies named in ``names_text`` with their options and materials;
    the names of the rigid ones (``-body_NAME_rigid true``) are appended to ``rigid``."""
    from petscmpm.registry import Registry

    names = [s for s in names_text.replace(" ", "").split(",") if s]
    if not names:
        raise UserError("option -scene_bodies: value '' is not allowed; name at least one "
                        "body (names [a-z][a-z0-9]*, comma-separated)")
    for n in names:
        if not NAME_RE.match(n):
            raise UserError(f"option -scene_bodies: value {names_text!r} is not allowed; body "
                            f"name {n!r} must match [a-z][a-z0-9]* (no underscore)")
    if len(set(names)) != len(names):
        raise UserError(f"option -scene_bodies: value {names_text!r} is not allowed; a body "
                        "name appears twice")
    _refuse_unknown_bodies(reader, names)
    registry = Registry()
    ppc_default = reader.get("mpm_ppc")
    base_dir = _options_dir(reader)
    out = []
    for n in names:
        i = len(out)
        pre = f"body_{n}_"
        reader.declare(*body_options(pre, ppc_default, registry.names("materials")))
        if reader.get(pre + "rigid"):
            if rigid is None:
                raise UserError(f"option -{pre}rigid: value 'true' is not allowed here")
            rigid.append(n)
            continue
        spec = reader.get(pre + "geometry") if reader.is_set(pre + "geometry") else ""
        if not spec:
            raise UserError(f"option -{pre}geometry: missing; body {n} needs a region "
                            "(box:, polygon:, disk:, annulus: or mesh:FILE)")
        region = geometry.parse(spec, dim, pre + "geometry", base_dir)
        _inside_grid(region, lo, hi, pre + "geometry", spec)
        mat_name = reader.get(pre + "material")
        cls = registry.get("materials", mat_name, pre + "material")
        material = cls(PrefixedReader(reader, pre), dim, None)
        seed_mode = reader.get(pre + "seed")
        if seed_mode == "elements" and not isinstance(region, geometry.MeshRegion):
            raise UserError(f"option -{pre}seed: value 'elements' is not allowed with "
                            f"-{pre}geometry {spec}; seeding on elements needs a 2D mesh:FILE")
        velocity = reader.get(pre + "velocity")
        if velocity and len(velocity) != dim:
            raise UserError(f"option -{pre}velocity: value {','.join(map(str, velocity))!r} "
                            f"is not allowed; give {dim} components")
        k0 = reader.get(pre + "k0")
        if k0 < 0:
            nu = getattr(material, "nu", 0.0)
            k0 = nu / (1.0 - nu)  # elastic K0 of a laterally confined layer
        body = Body(n, i, region, material, reader.get(pre + "ppc"), seed_mode,
                    reader.get(pre + "overlay"), tuple(velocity), k0)
        body.profiles = _read_profiles(reader, pre, material)
        out.append(body)
    return out


def _options_dir(reader):
    """Directory of the base options file (mesh paths are relative to it)."""
    return getattr(reader, "base_dir", "")


def _inside_grid(region, lo, hi, option, spec):
    if np.any(region.hi < lo) or np.any(region.lo > hi):
        box = ",".join(f"{v:g}" for v in (*lo, *hi))
        raise UserError(f"option -{option}: value {spec!r} is not allowed; the region lies "
                        f"outside the grid box {box} (-scene_domain)")


def _refuse_unknown_bodies(reader, names):
    for opt in reader.database.getAll():
        if opt.startswith("body_"):
            body = opt[5:].split("_", 1)[0]
            if body not in names:
                raise UserError(f"option -{opt}: unknown body {body!r}; the bodies of "
                                f"-scene_bodies are {','.join(names)}")


# ------------------------------------------------------------------------ profiles
def _read_profiles(reader, pre, material):
    """-body_NAME_profile_PARAM z1,v1,...: PARAM must be a real parameter the material
    declared (its option name without mpm_ and the body prefix) and accept a profile."""
    out = {}
    allowed = getattr(material, "profile_parameters", ())
    for opt in list(reader.database.getAll()):
        if not opt.startswith(pre + "profile_"):
            continue
        param = opt[len(pre + "profile_"):]
        reader.declare(Option(opt, "reals", (), "body: parameter profile z1,v1,z2,v2,..."))
        declared = reader.declared.get(pre + param)
        if param not in allowed or declared is None or declared.kind != "real":
            raise UserError(f"option -{opt}: unknown parameter {param!r} for a profile of "
                            f"material {material.name}; allowed: "
                            + ("|".join(allowed) if allowed else "none"))
        vals = reader.get(opt)
        if len(vals) < 4 or len(vals) % 2:
            raise UserError(f"option -{opt}: value {','.join(map(str, vals))!r} is not "
                            "allowed; give pairs z1,v1,z2,v2,... (at least two)")
        z, v = np.array(vals[0::2]), np.array(vals[1::2])
        if np.any(np.diff(z) <= 0):
            raise UserError(f"option -{opt}: value {','.join(f'{x:g}' for x in vals)!r} is "
                            "not allowed; the elevations z1 < z2 < ... must increase")
        for x in v:  # every value within the parameter's own range (its option's)
            try:
                parse_value(declared, repr(float(x)))
            except OptionError:
                raise UserError(f"option -{opt}: value {','.join(f'{x:g}' for x in vals)!r} "
                                f"is not allowed; {param} {declared.allowed()}") from None
        material.check_profile(param, v, opt)
        out[param] = (z, v)
    return out


def apply_profiles(sim, bodies, only_missing=None):
    """Each profiled parameter becomes particle data of the body's material, linear in the
    particle's reference elevation (the last coordinate of X0) and constant beyond the
    ends.  ``only_missing``: after a restore, only the bodies whose profile fields the
    restored state lacked (their masses were restored)."""
    from petscmpm.materials.per_body import ParticleRange

    parts = sim.particles
    for b in bodies:
        if not b.profiles:
            continue
        values = b.profiles
        if only_missing is not None:
            own = {f for f, _, _ in b.material.fields()}
            if not own & only_missing:
                continue
            values = {k: v for k, v in values.items() if k != "density"}
        r0, r1 = parts.body_range(b.index)
        with parts.access("X0") as X0:
            z = X0[r0:r1, -1].copy()
        b.material.set_profiles(ParticleRange(parts, r0, r1),
                                {p: np.interp(z, zp, vp) for p, (zp, vp) in values.items()})


def apply_velocities(sim, bodies):
    parts = sim.particles
    with parts.access("v") as v:
        for b in bodies:
            if b.velocity:
                r0, r1 = parts.body_range(b.index)
                v[r0:r1] = b.velocity


# ------------------------------------------------------------------------- seeding
def seed(sim, bodies):
    """Fill the swarm with every body's particles (this rank's cells), grouped by body.
    Returns the (n, dim, dim) initial domain half vectors in the swarm's order."""
    grid, dim, parts = sim.grid, sim.dim, sim.particles
    shape_ppc = sim.ppc
    if not hasattr(sim.shape, "initialize"):
        for b in bodies:
            if b.ppc != shape_ppc or b.seed_mode == "elements":
                what = (f"-{b.prefix}ppc {b.ppc}" if b.ppc != shape_ppc
                        else f"-{b.prefix}seed elements")
                raise UserError(f"option -mpm_shape: value '{sim.shape_name}' is not allowed "
                                f"with {what}; its particle size follows -mpm_ppc for every "
                                "particle (use cpgimp, cpdi1, cpdi2 or one ppc)")
    ncells = int(np.prod(grid.ncells))
    blocks, next_block = {}, 0
    me = grid.comm.getRank()
    pieces = []  # per body: dict(X, vol, ids, overlay)
    for b in bodies:
        if b.seed_mode == "lattice" and not b.overlay and b.ppc in blocks:
            block = blocks[b.ppc]
        else:
            block = next_block
            if b.seed_mode == "lattice":
                next_block += ncells * b.ppc**dim
                if not b.overlay:
                    blocks[b.ppc] = block
        if b.seed_mode == "lattice":
            X, ids = lattice_points(grid, b.ppc, block)
            keep = b.region.contains(X)
            X, ids = X[keep], ids[keep]
            vol = np.full(X.shape[0], (grid.h / b.ppc) ** dim)
        else:
            Xall, vall = b.region.quadrature_points(b.ppc)
            outside = ~grid.inside(Xall)
            if np.any(outside):
                raise UserError(f"option -{b.prefix}geometry: value {b.region.describe()!r} "
                                "is not allowed; its mesh reaches outside the grid box "
                                "(-scene_domain)")
            mine = np.flatnonzero(grid.owner_rank_of_cells(grid.cell_of(Xall)) == me)
            X, vol, ids = Xall[mine], vall[mine], block + mine
            next_block += Xall.shape[0]
        if not b.overlay:  # a later body overwrites the earlier ones where they overlap
            for p in pieces:
                if not p["overlay"] and p["X"].shape[0]:
                    drop = b.region.contains(p["X"])
                    for key in ("X", "vol", "ids"):
                        p[key] = p[key][~drop]
        pieces.append({"X": X, "vol": vol, "ids": ids, "overlay": b.overlay})
    if next_block >= np.iinfo(np.int32).max and np.dtype(parts.fields["id"][1]).itemsize == 4:
        raise UserError("the scene's particle ids exceed a 32-bit PETSc integer; use fewer "
                        "bodies with their own ppc or a coarser grid")
    counts = sim.mpi.allreduce(np.array([p["X"].shape[0] for p in pieces]))
    for b, c in zip(bodies, counts, strict=True):
        if c == 0:
            raise UserError(f"option -{b.prefix}geometry: value {b.region.describe()!r} is "
                            f"not allowed; body {b.name} receives no particle (it is "
                            "smaller than the particle spacing or covered by later bodies)")
    X = np.concatenate([p["X"] for p in pieces]).reshape(-1, dim)
    vol = np.concatenate([p["vol"] for p in pieces])
    ids = np.concatenate([p["ids"] for p in pieces])
    body = np.concatenate([np.full(p["X"].shape[0], i) for i, p in enumerate(pieces)])
    mass = vol * np.concatenate([np.full(p["X"].shape[0], b.material.density)
                                 for p, b in zip(pieces, bodies, strict=True)])
    parts.fill(X, vol, mass, ids, body)
    parts.group_by_body(len(bodies))
    # initial domain half vectors: (h/k)/2 on the lattice, the square (cube) of equal area
    # (volume) else
    half = 0.5 * (np.sqrt(vol) if dim == 2 else np.cbrt(vol) if dim == 3 else vol)
    return half[:, None, None] * np.eye(dim)[None]


def body_summary(sim, bodies):
    """Per body: particle count, mass, kinetic and strain energy, linear momentum and the
    centre of mass (all ranks summed; totals over the revolution in an axisymmetric run)."""
    parts = sim.particles
    dim = sim.dim
    # columns: count, mass, kinetic, momentum (dim), first moment sum m x (dim), sum m x x v
    local = np.zeros((len(bodies), 4 + 2 * dim))
    with parts.access("mass", "v", "x") as (m, v, x):
        for b in bodies:
            r0, r1 = parts.body_range(b.index)
            mb, vb, xb = m[r0:r1], v[r0:r1], x[r0:r1]
            ang = float((mb[:, 0] * (xb[:, 0] * vb[:, 1] - xb[:, 1] * vb[:, 0])).sum()) \
                if dim == 2 else 0.0
            local[b.index] = (r1 - r0, mb.sum(),
                              0.5 * float((mb[:, 0] * (vb ** 2).sum(axis=1)).sum()),
                              *(mb * vb).sum(axis=0), *(mb * xb).sum(axis=0), ang)
    strain = sim.material.body_strain_energies(parts)
    tot = sim.mpi.allreduce(np.concatenate([local, strain[:, None]], axis=1))
    P, S = tot[:, 3:3 + dim], tot[:, 3 + dim:3 + 2 * dim]
    centre = S / np.maximum(tot[:, 1:2], 1e-300)
    # 2D spin, the angular momentum about the body's own centre c: sum m x x v - c x P
    spin = tot[:, -2] - (centre[:, 0] * P[:, 1] - centre[:, 1] * P[:, 0]) if dim == 2 else None
    tot[:, 1:] *= sim.geometry.total_factor
    return {b.name: {"particles": int(round(tot[b.index, 0])), "mass": float(tot[b.index, 1]),
                     "kinetic": float(tot[b.index, 2]), "strain": float(tot[b.index, -1]),
                     "momentum": tot[b.index, 3:3 + dim].tolist(),
                     "centre": centre[b.index].tolist(),
                     **({"spin": float(spin[b.index]) * sim.geometry.total_factor}
                        if dim == 2 else {}),
                     "material": b.material.name} for b in bodies}
