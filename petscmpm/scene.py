"""The generic case ``-mpm_case scene``: bodies, materials and loads described by options.

    -scene_domain x0,y0,x1,y1            the grid box (x0,x1 in 1D, x0,y0,z0,x1,y1,z1 in 3D)
    -scene_bodies soil,footing           bodies in order; a later one overwrites an earlier
    -body_soil_geometry polygon:...      where they overlap, unless it is an overlay
    -body_soil_material tresca           and its parameters: -body_soil_E, -body_soil_tresca_su
    -body_soil_profile_tresca_su z1,v1,z2,v2,...   a parameter piecewise linear in elevation

Seeding (``petscmpm.bodies``), the initial K0 stress (``petscmpm.initial_stress``),
boundary conditions on regions (``petscmpm.regions``) and the excavation
(``petscmpm.excavation``) and surface loads (``petscmpm.loads``) each live in their own
module; this one reads the scene's
options and hands the pieces to the simulation.
"""

from __future__ import annotations

import numpy as np

from petscmpm import bodies as bodies_mod
from petscmpm import regions
from petscmpm.case import Case
from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.particles import INT, REAL

OPTIONS = (
    Option("scene_domain", "reals", (), "scene: grid box x0,x1 (1D), x0,y0,x1,y1 (2D) or "
           "x0,y0,z0,x1,y1,z1 (3D) [m]"),
    Option("scene_bodies", "string", "", "scene: comma-separated body names in order "
           "(names [a-z][a-z0-9]*); body NAME's options are -body_NAME_*"),
    Option("scene_initial_stress", "choice", "none", "scene: initial stress; k0 gives "
           "sigma_v from the weight of the material above each particle and sigma_h = "
           "sigma_zz = K0 sigma_v (-body_NAME_k0)", choices=("none", "k0")),
    Option("scene_excavation", "string", "", "scene: region (geometry syntax) whose particles "
           "are removed at -scene_excavation_time"),
    Option("scene_excavation_time", "real", -1.0, "scene: time of the excavation [s] "
           "(default: the start of the stage whose options set it)"),
    Option("scene_reaction_file", "string", "", "scene: CSV of time, displacement and "
           "reaction force of every region boundary condition per step"),
    Option("scene_gravity_ramp", "real", 0.0, "scene: explicit runs ramp gravity up "
           "linearly over this time [s] (0 = at once; the implicit stepper ramps over "
           "-mpm_load_steps)", minimum=0.0),
)


class Scene(Case):
    name = "scene"
    prefix = "scene_"
    shape_options = ("scene_domain",)  # set the domain/region
    dims = (1, 2, 3)

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.add_prefix("body_")
        reader.declare(*OPTIONS)
        dom = reader.get("scene_domain")
        if len(dom) != 2 * dim:
            raise UserError(f"option -scene_domain: value {','.join(f'{v:g}' for v in dom)!r} "
                            f"is not allowed; give {2 * dim} numbers "
                            + ("x0,x1", "x0,y0,x1,y1", "x0,y0,z0,x1,y1,z1")[dim - 1]
                            + ("" if dom else " (the option is required with -mpm_case scene)"))
        self.lo, self.hi = np.array(dom[:dim]), np.array(dom[dim:])
        if np.any(self.hi <= self.lo):
            raise UserError(f"option -scene_domain: value {','.join(f'{v:g}' for v in dom)!r} "
                            "is not allowed; the upper corner must lie above the lower one")
        names = reader.get("scene_bodies") if reader.is_set("scene_bodies") else ""
        rigid_names = []
        self.bodies = bodies_mod.read_bodies(reader, dim, names, self.lo, self.hi, rigid_names)
        if not self.bodies:
            raise UserError(f"option -scene_bodies: value {names!r} is not allowed; every "
                            "body is rigid (a scene needs a deformable one)")
        self.rigid = []
        if rigid_names:
            from petscmpm.rigid import read_rigid_bodies

            self.rigid = read_rigid_bodies(reader, dim, rigid_names,
                                           bodies_mod._options_dir(reader),
                                           [b.name for b in self.bodies])
        for b in self.bodies:  # total-form models carry an initial stress (K0, stages)
            b.material.prestress = True
        self.initial_stress = reader.get("scene_initial_stress")
        self.region_bcs = regions.read_region_bcs(reader, dim)
        from petscmpm.loads import NodalLoads, read_loads

        self.loads = NodalLoads(read_loads(reader, dim))
        self.reaction_file = reader.get("scene_reaction_file") if self.region_bcs else ""
        self._moving = any(bc.moving for bc in self.region_bcs)
        from petscmpm.excavation import Excavation

        self.excavation = Excavation.read(reader, dim, self.lo, self.hi)
        from petscmpm.pore_water import WaterTable

        self.water = WaterTable(reader)
        self.gravity_ramp = reader.get("scene_gravity_ramp")
        if self.gravity_ramp > 0 and reader.get("mpm_stepper") == "implicit":
            raise UserError(f"option -scene_gravity_ramp: value {self.gravity_ramp:g} is not "
                            "allowed with -mpm_stepper implicit; its quasi-static loads ramp "
                            "over -mpm_load_steps")
        self._gravity0 = None

    # ------------------------------------------------------------ Case API
    def domain(self):
        return tuple(self.lo), tuple(self.hi)

    def rigid_bodies(self):
        return self.rigid

    def material_set(self):
        from petscmpm.materials.per_body import MaterialSet

        return MaterialSet([b.name for b in self.bodies], [b.material for b in self.bodies])

    def fields(self):
        return [("body", 1, INT), ("X0", self.dim, REAL), *self.water.fields(self.dim)]

    def seed(self, sim):
        """Seed every body (lattice or mesh elements), grouped by body; returns the domain
        half vectors of this rank's particles for the shape."""
        return bodies_mod.seed(sim, self.bodies)

    def initialize(self, sim):
        bodies_mod.apply_profiles(sim, self.bodies)
        bodies_mod.apply_velocities(sim, self.bodies)

    def after_setup(self, sim):
        """Once the materials hold their initial state: K0 stress, region BCs, an
        excavation due at the start (a continued run has its state already)."""
        if self.initial_stress == "k0" and not sim.restarted:
            from petscmpm.initial_stress import k0_stress

            k0_stress(sim, self.bodies)
        sim.check_paths({"scene_reaction_file": self.reaction_file})
        regions.apply(sim, self.region_bcs, sim.time)
        self.water.start(sim)  # pore pressure into the total stress (undrained stage)
        self.excavation.maybe_apply(sim, sim.time)
        if self.reaction_file and sim.starts_csv(self.reaction_file):
            with open(self.reaction_file, "w") as fh:
                fh.write(",".join(["step", "time"] + [
                    f"{bc.name}_{q}_{c}" for bc in self.region_bcs for q in ("u", "R")
                    for c in "xyz"[: self.dim]]) + "\n")

    def adopt(self, sim, missing):
        """Profiles held in fields the restored state lacked are applied again."""
        bodies_mod.apply_profiles(sim, self.bodies, only_missing=set(missing))

    def before_step(self, sim, time):
        self.excavation.maybe_apply(sim, time)
        if self._moving:  # a moving region's nodes are found again where it now is
            regions.apply(sim, self.region_bcs, time)
        if self.gravity_ramp > 0:  # g(t) = g min(t / T_ramp, 1) at the step's start
            if self._gravity0 is None:
                self._gravity0 = sim.assembly.gravity.copy()
            sim.assembly.gravity = self._gravity0 * min(time / self.gravity_ramp, 1.0)

    def body_force(self, sim, time):
        """Surface loads and buoyancy at the time the stepper evaluates its forces."""
        self.water.body_force(sim)
        if self.loads.loads:
            sim.assembly.nodal_load = self.loads.at(sim, time)

    def after_step(self, sim, time):
        if not self.region_bcs:
            return
        regions.reactions(sim, self.region_bcs)
        if self.reaction_file and sim.mpi.rank == 0:
            vals = [sim.step_count, time]
            for bc in self.region_bcs:
                u = bc.shift() * (time - sim.run_state.get(f"region_{bc.name}_t0", 0.0)) \
                    if bc.moving else np.zeros(self.dim)
                vals += [*u, *bc.reaction]
            with open(self.reaction_file, "a") as fh:
                fh.write(",".join(repr(float(v)) for v in vals) + "\n")

    def summary(self, sim):
        out = {"bodies": bodies_mod.body_summary(sim, self.bodies)}
        if self.rigid:
            out["rigid"] = {b.name: b.summary() for b in self.rigid}
        for c in sim.couplings:  # between the bodies' velocity fields (petscmpm.multifield)
            if hasattr(c, "layout"):
                out["contact"] = c.summary()
        if self.region_bcs:
            out["regions"] = {bc.name: {"reaction": bc.reaction.tolist(), "displacement": (
                bc.shift() * (sim.time - sim.run_state.get(f"region_{bc.name}_t0", 0.0))
                if bc.moving else np.zeros(self.dim)).tolist()} for bc in self.region_bcs}
        if self.excavation.region is not None:
            out["excavation"] = self.excavation.summary()
        if self.loads.loads:
            out["loads"] = {ld.name: ld.describe() for ld in self.loads.loads}
        if self.water.z is not None:
            out["water_table"] = self.water.describe()
        return out

    def state(self):
        """What a checkpoint must keep of the scene: whether its excavation happened."""
        e = self.excavation
        return {"excavation_spec": e.spec, "excavation_done": int(e.done),
                "excavation_particles": e.removed, "excavation_mass": e.mass}

    def restore_state(self, state):
        """A continued run (restart or next stage) does not excavate the same region twice."""
        e = self.excavation
        if e.region is not None and state.get("excavation_spec") == e.spec:
            e.done = bool(state.get("excavation_done", 0))
            e.removed = int(state.get("excavation_particles", 0))
            e.mass = float(state.get("excavation_mass", 0.0))
