"""A simulation assembled from the options database: grid, particles and plugins.

The time loop (``run``) reads as the MPM pipeline:
    dt -> case body force -> stepper.step (shape, P2G, residual, grid update, G2P, material)
    -> outside-grid policy -> migration -> monitor / output
"""

from __future__ import annotations

import json
import os
import resource
import time as wallclock

import numpy as np
from petsc4py import PETSc

from petscmpm import dimensions, transfer
from petscmpm.errors import UserError
from petscmpm.grid import FACES, Grid
from petscmpm.options import Option
from petscmpm.particles import OUTSIDE_POLICIES, Particles, core_fields
from petscmpm.registry import Registry
from petscmpm.residual import ResidualAssembly, ShapeCache
from petscmpm.timers import PhaseTimers


def core_options(registry):
    return (
        Option("mpm_case", "choice", "mms_vibration", "scene to run",
               choices=registry.names("cases")),
        Option("mpm_dim", "choice", "1", "spatial dimension (3D: petscmpm.dimensions)",
               choices=("1", "2", "3")),
        Option("mpm_h", "real", 0.125, "cell size h [m]", minimum=0.0, strict_min=True),
        Option("mpm_ppc", "int", 2, "particles per cell per direction", minimum=1, maximum=8),
        Option("mpm_shape", "choice", "linear", "shape functions",
               choices=registry.names("shapes")),
        Option("mpm_material", "choice", "", "constitutive model (default: the case's)",
               choices=registry.names("materials")),
        Option("mpm_stepper", "choice", "explicit", "time stepper",
               choices=registry.names("steppers")),
        Option("mpm_twophase", "choice", "none", "pore water: none (dry or total stress), or "
               "up (implicit u-p consolidation, petscmpm.steppers.biot), or double_point "
               "(explicit solid and water points, petscmpm.steppers.double_point)",
               choices=("none", "up", "double_point")),
        Option("mpm_final_time", "real", 0.02, "end time T [s]", minimum=0.0, strict_min=True),
        Option("mpm_max_steps", "int", 10**9, "stop after this many steps", minimum=1),
        Option("mpm_gravity", "reals", (), "gravitational acceleration vector [m/s^2]"),
        Option("mpm_filter", "choice", "none", "particle-state filter: the null-space filter "
               "by local QR on each cell (seed §4.2), or none", choices=("none", "nullspace")),
        Option("mpm_outside", "choice", "stop", "particles leaving the grid: stop the run "
               "naming the particle, or delete and count them", choices=OUTSIDE_POLICIES),
        Option("mpm_mass_tol", "real", 1e-12, "nodes lighter than this fraction of the "
               "lightest particle's mass are inactive", minimum=0.0),
        Option("mpm_monitor", "int", 0, "progress line every K steps (0 = none)", minimum=0),
        Option("mpm_monitor_seconds", "real", 0.0, "progress line every S seconds of wall "
               "time (0 = none; with -mpm_monitor, whichever comes first)", minimum=0.0),
        Option("mpm_energy_file", "string", "", "CSV time series of the energies (kinetic, "
               "strain, external work, total) and momenta"),
        Option("mpm_energy_interval", "int", 1, "steps between rows of -mpm_energy_file",
               minimum=1),
        Option("mpm_summary", "string", "", "write a JSON run summary to this file"),
        Option("mpm_debug", "bool", False, "print the Python traceback of an internal error "
               "(bad input is always one line)"),
        Option("mpm_output", "string", "", "output file stem: STEM.h5 + STEM.xdmf "
               "(empty = no output)"),
        Option("mpm_output_interval", "int", 0, "write output every K steps (0 = first and "
               "last step only)", minimum=0),
        Option("mpm_output_layout", "choice", "gathered", "gathered: rank 0 writes every "
               "particle to one STEM.h5 (meshio reads STEM.xdmf); per_rank: every rank its "
               "own STEM_rank<k>.h5, one XDMF index of the pieces (ParaView; no rank holds "
               "more than its particles; python -m petscmpm.convert merges them for meshio), "
               "and checkpoints in pieces the same way",
               choices=("gathered", "per_rank")),
        Option("mpm_output_fields", "string", "v,stress", "comma-separated particle fields "
               "written besides x and id"),
        Option("mpm_checkpoint", "string", "", "checkpoint file stem: STEM-<step>.h5, "
               "written atomically, the last two kept (empty = none)"),
        Option("mpm_checkpoint_interval", "int", 0, "steps between checkpoints (0 = at the "
               "end of the run only)", minimum=0),
        Option("mpm_stages", "string", "", "run as stages: comma-separated options files "
               "applied in turn on top of these options (petscmpm.stages)"),
        Option("mpm_restart", "string", "", "continue from this checkpoint file (time, step, "
               "particles, stepper state); -mpm_final_time and -mpm_max_steps stay totals"),
        *[Option(f"mpm_bc_{f}", "string", "", f"boundary condition on the {f} face: "
                 "free|roller|fixed|friction:MU (a rigid wall with Coulomb friction MU that "
                 "the material may leave, petscmpm.walls; default: the case's, else free)")
          for f in FACES],
    )


def _resident_mib():
    """This process's resident memory now [MiB] (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return 0.0


def _catalog_names(database):
    """A function giving every option some plugin declares (petscmpm.catalog), for the
    check of unread options: called only if one was left."""
    def names():
        from petscmpm.catalog import declare_all
        from petscmpm.options import OptionReader

        return set(declare_all(OptionReader(database)).declared)
    return names


class Simulation:
    """Everything one run needs; two Simulations in one process do not share state."""

    def __init__(self, reader, comm=None, handoff=None, ownership=None):
        """``handoff``: the state (``io.checkpoint.collect``) a previous stage ended with,
        or every rank's own share of this run's state (``local_state``: a rebalance,
        ``rebuild``); ``ownership``: the grid's ownership ranges (petscmpm.balance)."""
        t_init = wallclock.perf_counter()
        self.comm = comm or PETSc.COMM_WORLD
        self.mpi = self.comm.tompi4py()
        self.reader = reader
        self.registry = Registry()
        reader.declare(*core_options(self.registry))
        get = reader.get
        # a continued run (restart or a later stage) appends to its output files
        self.continuing = handoff is not None or reader.is_set("mpm_restart")
        rebuilding = handoff is not None and handoff.get("kind") == "local"
        # a stage that continues the previous one (a rebuild continues this stage)
        self.new_stage = handoff is not None and not rebuilding
        self.dim = int(get("mpm_dim"))
        self.case_name = get("mpm_case")
        case_cls = self.registry.get("cases", self.case_name, "mpm_case")
        if case_cls.prefix:
            reader.add_prefix(case_cls.prefix)
        if self.dim not in case_cls.dims:
            raise UserError(f"option -mpm_dim: value '{self.dim}' is not allowed; case "
                            f"{self.case_name} supports {'|'.join(map(str, case_cls.dims))}")
        self.case = case_cls(reader, self.dim)
        self.h = get("mpm_h")
        self.ppc = get("mpm_ppc")
        self.shape_name = get("mpm_shape")
        shape_cls = self.registry.get("shapes", self.shape_name, "mpm_shape")
        dimensions.require(self.registry, "shapes", "mpm_shape", self.shape_name, shape_cls,
                           self.dim)
        self.shape = shape_cls(reader, self.dim, self.ppc)
        self.material = self.case.material_set()
        if self.material is None:
            mat_name = get("mpm_material") or self.case.default_material
            mat_cls = self.registry.get("materials", mat_name, "mpm_material")
            dimensions.require(self.registry, "materials", "mpm_material", mat_name, mat_cls,
                               self.dim)
            self.material = mat_cls(reader, self.dim, self.case.material_parameters())
        case_end = self.case.final_time(self.material) if hasattr(self.case, "final_time") else None
        if case_end is not None and reader.is_set("mpm_final_time"):
            raise UserError(f"option -mpm_final_time: value {get('mpm_final_time'):g} is not "
                            f"allowed with case {self.case_name}, which sets the end time "
                            f"({case_end:g} s) from its own options")
        self.final_time = get("mpm_final_time") if case_end is None else case_end
        self.max_steps = get("mpm_max_steps")
        self.max_steps_given = reader.is_set("mpm_max_steps")  # a deliberate cut-off
        gravity = self.case.gravity()
        if gravity is None:
            gravity = get("mpm_gravity") or (0.0,) * self.dim
        if len(gravity) != self.dim:
            raise UserError(f"option -mpm_gravity: value {','.join(map(str, gravity))!r} is not "
                            f"allowed; give {self.dim} components")
        self.outside = get("mpm_outside")
        self.monitor_every = get("mpm_monitor")
        self.monitor_seconds = get("mpm_monitor_seconds")
        # set by the command line's SIGINT/SIGTERM handler: [0] -> 1 asks the run to stop
        # at the next step boundary (checked collectively), with summary and checkpoint
        self.stop_flag = None
        self.stop_signal = 0  # the signal that stopped the run (the largest over the ranks)
        self.energy_file = get("mpm_energy_file")
        self.energy_every = get("mpm_energy_interval") if self.energy_file else 0
        self.summary_file = get("mpm_summary")
        get("mpm_debug")  # read by the command line's handler of internal errors
        self.check_paths({"mpm_summary": self.summary_file, "mpm_energy_file": self.energy_file,
                           "mpm_output": get("mpm_output") and get("mpm_output") + ".h5",
                           "mpm_checkpoint": get("mpm_checkpoint")
                           and get("mpm_checkpoint") + "-0.h5"})

        from petscmpm.walls import parse_bc

        bcs = {f: parse_bc(f"mpm_bc_{f}", v) for f, v in self.case.boundary_conditions().items()}
        for f in FACES[: 2 * self.dim]:
            v = get(f"mpm_bc_{f}")
            if v:
                bcs[f] = parse_bc(f"mpm_bc_{f}", v)
        dimensions.check_features(reader, self.dim, bcs)
        lo, hi = self.case.domain()
        from petscmpm import axisymmetry

        self.geometry = axisymmetry.make(reader, self.dim)
        self.geometry.check(self, get("mpm_stepper"), self.shape_name, lo, bcs, reader)
        if self.geometry.hoop:
            self.geometry.adopt_materials(self.material)
        stepper_cls = self.registry.get("steppers", get("mpm_stepper"), "mpm_stepper")
        dimensions.require(self.registry, "steppers", "mpm_stepper", get("mpm_stepper"),
                           stepper_cls, self.dim)
        if get("mpm_twophase") == "up":
            if get("mpm_stepper") != "implicit":
                raise UserError(f"option -mpm_twophase: value 'up' is not allowed with "
                                f"-mpm_stepper {get('mpm_stepper')}; use -mpm_stepper implicit")
            from petscmpm.steppers.biot import BiotStepper as stepper_cls
        elif get("mpm_twophase") == "double_point":
            if get("mpm_stepper") != "explicit":
                raise UserError(f"option -mpm_twophase: value 'double_point' is not allowed "
                                f"with -mpm_stepper {get('mpm_stepper')}; use -mpm_stepper "
                                "explicit")
            from petscmpm.steppers.double_point import DoublePointStepper as stepper_cls
        stencil = self.shape.stencil_width
        if hasattr(stepper_cls, "grid_stencil"):
            stencil = max(stencil, stepper_cls.grid_stencil(reader, self.shape))
        _check_memory(lo, hi, self.h, self.ppc, self.dim)
        if ownership is None:  # a balanced run's restart or next stage keeps its ranges
            ownership = _kept_ownership(self.mpi, handoff, get("mpm_restart"), lo, hi,
                                        self.h, stencil)
        try:
            self.grid = Grid(self.comm, self.dim, lo, hi, self.h, stencil, bcs, ownership)
            self.material.adopt_grid(self.h)
        except UserError as err:
            raise self._blame_case(err, "the domain", get("mpm_h")) from None

        # couplings between the material and walls or rigid bodies (after the grid update)
        self.couplings = []

        def need_couplings(option, value, what):
            if not getattr(stepper_cls, "couplings", False):
                raise UserError(f"option -{option}: value '{value}' is not allowed with "
                                f"-mpm_stepper {get('mpm_stepper')}; {what} need explicit or "
                                "genalpha")

        friction = [f for f, k in bcs.items() if isinstance(k, tuple)]
        if friction:
            need_couplings(f"mpm_bc_{friction[0]}", f"friction:{bcs[friction[0]][1]:g}",
                           "frictional walls")
            from petscmpm.walls import FrictionWalls

            self.couplings.append(FrictionWalls(self.grid))
        rigid = self.case.rigid_bodies()
        if rigid:
            need_couplings(f"body_{rigid[0].name}_rigid", "true", "rigid bodies")
            from petscmpm.rigid import CONTACT_GAP, RigidContact

            reader.declare(CONTACT_GAP)
            self.couplings.append(RigidContact(rigid, reader.get("contact_gap") * self.h))
        from petscmpm import multifield

        opt = reader.database.getString
        self.field_layout = multifield.read_fields(reader, self.case, get("mpm_stepper"), {
            k: opt(k, "") for k in ("mpm_geometry", "mpm_velocity_update", "mpm_projection",
                                    "mpm_filter", "mpm_shape", "mpm_antilocking",
                                    "mpm_twophase")})
        if self.field_layout.multi:  # contact between the bodies' fields before walls and rigid
            self.couplings.insert(0, multifield.BodyContact(
                reader, self.field_layout, [b.name for b in self.case.bodies]))
        self.stepper = stepper_cls(reader, self)
        uses_solver = getattr(self.stepper, "uses_solver", False)
        # in a run of stages a solver option counts as used if any stage had a solver
        reader.solver_allowed = uses_solver or (reader.stage_mode is not None
                                                and reader.solver_allowed)
        from petscmpm.balance import LoadBalance

        self.balance = LoadBalance(reader, self)
        self.filter = None
        if get("mpm_filter") == "nullspace":
            from petscmpm.nullspace import NullSpaceFilter

            self.filter = NullSpaceFilter(reader, self)

        fields = core_fields(self.dim) + self.shape.fields() + self.material.fields()
        fields += self.stepper.fields() + self.case.fields() + self.geometry.fields()
        self.particles = Particles(self.comm, self.dim, fields)
        domains = self.case.seed(self)
        if domains is NotImplemented:
            domains = None
            points = self.case.seed_points(self.h, self.ppc)
            if points is None:
                try:
                    self.particles.seed(self.grid, self.ppc, self.material.density,
                                        self.case.region())
                except UserError as err:
                    raise self._blame_case(err, "the region", get("mpm_h")) from None
            else:
                X, vol, *rest = points
                _, domains = self.particles.seed_points(self.grid, X, vol,
                                                        self.material.density,
                                                        rest[0] if rest else None)
        if hasattr(self.shape, "initialize"):
            self.shape.initialize(self.particles, self.grid, domains)
        self.geometry.weight(self.particles)  # per radian in an axisymmetric run
        self.mass_tol_fraction = get("mpm_mass_tol")
        particle_mass = self.material.density * (self.h / self.ppc) ** self.dim
        if self.geometry.hoop:  # per radian: the lightest particle is the one nearest the axis
            with self.particles.access("mass") as m:
                particle_mass = self.mpi.allreduce(float(m.min(initial=np.inf)), op=_min())
        self.mass_tol = self.mass_tol_fraction * particle_mass
        self.timers = PhaseTimers()
        self.cache = ShapeCache(self.shape.nodes_per_particle(), self.dim)
        self.assembly = ResidualAssembly(self.grid, gravity, self.stepper.p2g_vectors,
                                         hoop=self.geometry.hoop, fields=self.field_layout.count)
        for c in self.couplings:
            c.setup(self)

        from petscmpm.io.xdmf import OutputWriter  # h5py only when output is used
        stem = get("mpm_output")
        # without an output file, its interval and fields mean nothing: left unread, they
        # are refused as unused options
        self.output_interval = get("mpm_output_interval") if stem else 0
        names = [s for s in get("mpm_output_fields").split(",") if s] if stem else []
        if self.particles.has("body") and not reader.is_set("mpm_output_fields"):
            names.append("body")
        for k, s in enumerate(names):
            if s in ("x", "id") or s in names[:k]:
                raise UserError(f"option -mpm_output_fields: value {get('mpm_output_fields')!r} "
                                f"is not allowed; {s!r} is "
                                + ("written always" if s in ("x", "id") else "named twice"))
            if s not in self.particles.fields:
                raise UserError(f"option -mpm_output_fields: value {s!r} is not allowed; "
                                f"fields of this run: {','.join(sorted(self.particles.fields))}")
        # the layout of output and checkpoints: read when either is written
        layout = get("mpm_output_layout") if stem or get("mpm_checkpoint") else None
        self.output_layout = layout
        if stem and layout == "per_rank":
            from petscmpm.io.per_rank import PerRankWriter

            self.writer = PerRankWriter(self, stem, names)
        else:
            self.writer = OutputWriter(self, stem, names) if stem else None

        self.time = 0.0
        self.step_count = 0
        self.migrated = 0
        self.run_state = {}  # scalars a checkpoint keeps for the whole run
        self.case.initialize(self)
        if hasattr(self.stepper, "initialize_particles"):
            self.stepper.initialize_particles(self)
        self.material.initialize(self.particles)
        if self.particles.nbodies:  # bodies of their own density and spacing
            with self.particles.access("mass") as m:
                lightest = self.mpi.allreduce(float(m.min(initial=np.inf)), op=_min())
            self.mass_tol = self.mass_tol_fraction * lightest
        self.checkpoint_stem = get("mpm_checkpoint")
        self.checkpoint_every = get("mpm_checkpoint_interval") if self.checkpoint_stem else 0
        restart = get("mpm_restart")
        self.restarted = bool(restart) or handoff is not None
        if self.restarted:
            from petscmpm.io import checkpoint

            state = handoff if handoff is not None else checkpoint.read(restart, self.mpi)
            self._adopt(checkpoint.restore(self, state))
        self.run_start = (self.time, self.step_count)
        self.case.after_setup(self)
        if self.new_stage or "load_ramp" not in self.run_state:
            # quasi-static loads are ramped up from an unstressed start only: an initial
            # (K0) stress or a previous stage's state already carries them
            with self.particles.access("stress") as s:
                smax = self.mpi.allreduce(float(np.abs(s).max(initial=0.0)), op=_max())
            self.run_state["load_ramp"] = int(smax == 0.0)
        # the initial state may have moved particles (an initial displacement) out of the
        # cells they were seeded in: send them to their owners before the first P2G
        self.particles.handle_outside(self.grid, self.outside, 0, 0.0)
        self.migrated += self.particles.migrate(self.grid)
        reader.elsewhere = _catalog_names(reader.database)
        reader.check_left()
        self.setup_end = wallclock.perf_counter()
        self.first_step_began = 0.0
        self.setup_time = self.setup_end - t_init

    def _blame_case(self, err, what, h):
        """A grid or seeding error whose cause may be the case's own options (those that
        set its domain or region, ``Case.shape_options``): name the ones that were set
        first (collective: the database is the same on every rank)."""
        db = self.reader.database
        names = getattr(self.case, "shape_options", ())
        mine = [(k, v) for k, v in sorted(db.getAll().items()) if k in names]
        if not mine:
            return err
        given = ", ".join(f"-{k} {v}" for k, v in mine)
        msg = str(err)
        if msg.startswith("option -mpm_h: "):
            msg = msg.split("; ", 1)[-1]
        return UserError(f"option {given} (with -mpm_h {h:g}): {what} of case "
                         f"{self.case_name} is not allowed; {msg}")

    def _adopt(self, missing):
        """After a restore: state the checkpoint did not hold (another material or shape
        in this stage) is initialised from what it did hold."""
        if not missing:
            return
        if hasattr(self.shape, "initialize") and any(
                f in missing for f, _, _ in self.shape.fields()):
            self.shape.initialize(self.particles, self.grid, None)
        if "X0" in missing:
            with self.particles.access("x", "X0") as (x, X0):
                X0[:] = x
        self.case.adopt(self, missing)
        self.material.adopt(self.particles, missing)

    # -------------------------------------------------------------- queries
    def energies(self):
        """Global kinetic and strain energy (seed eq. 98-99), the external work and what
        frictional walls dissipated; totals over the revolution in an axisymmetric run.
        Collective."""
        with self.particles.access("mass", "v") as (m, v):
            ke = transfer.kinetic_energy(m, v)
        se = self.material.strain_energy(self.particles)
        df = sum(c.friction_dissipation() for c in self.couplings)  # this rank's share
        ke, se, we, df = self.mpi.allreduce(
            np.array([ke, se, self.stepper.external_work, df])) * self.geometry.total_factor
        for c in self.couplings:  # rigid bodies: totals already, the same on every rank
            ke += c.kinetic_energy()
            we += c.work()
        out = {"kinetic": float(ke), "strain": float(se), "external_work": float(we),
               "total": float(ke + se - we + df)}
        if self.couplings:  # E_kin + E_strain + D_friction - W_ext is conserved
            out["friction_dissipation"] = float(df)
        return out

    def momenta(self):
        """Total linear momentum (dim) and, in 2D, angular momentum about the origin,
        sum_p m_p x_p x v_p.  Collective."""
        with self.particles.access("mass", "x", "v") as (m, x, v):
            lin = (m * v).sum(axis=0)
            ang = float((m[:, 0] * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])).sum()) \
                if self.dim == 2 else 0.0
        tot = self.mpi.allreduce(np.concatenate([lin, [ang]])) * self.geometry.total_factor
        for c in self.couplings:  # free rigid bodies: totals already, the same on every rank
            tot[: self.dim] += c.momentum()
        out = {"linear": tot[: self.dim].tolist()}
        if self.dim == 2 and not self.geometry.hoop:
            out["angular"] = float(tot[-1])
        return out

    def map_to_grid(self):
        """Shape functions at the current positions and a P2G: the grid state that the
        particles imply now (output, diagnostics).  Collective."""
        from petscmpm.steppers.frames import evaluate_shapes

        name = self.stepper.affine_field()
        if hasattr(self.stepper, "fused_for") and self.stepper.fused_for(self):
            # the step's fused P2G: no shape cache (its memory is not needed)
            g = self.stepper.fused_p2g(self, self.shape.param(self.grid, self.particles))
            return self.field_layout.node_sum(g)
        evaluate_shapes(self)  # where the particles are owned (X0 in a total frame)
        if name is None:
            g = self.assembly.assemble(self.particles, self.cache)
        else:
            with self.particles.access(name) as affine:
                g = self.assembly.assemble(self.particles, self.cache, affine=affine,
                                           affine_kind=self.stepper.affine_kind(self.shape))
        return self.field_layout.node_sum(g)  # the bodies' fields summed per node

    def gather_fields(self, names):
        """All particles' fields on rank 0, sorted by id (None elsewhere).  Collective."""
        with self.particles.access("id", *names) as views:
            local = [np.array(a) for a in views]
        allp = self.mpi.gather(local, root=0)
        if self.mpi.rank != 0:
            return None
        cat = [np.concatenate([r[k] for r in allp]) for k in range(len(local))]
        order = np.argsort(cat[0][:, 0], kind="stable")
        return {name: a[order] for name, a in zip(("id", *names), cat, strict=True)}

    # ----------------------------------------------------------------- run
    def run(self):
        t0 = wallclock.perf_counter()
        self._print(f"petscmpm: case {self.case_name}, dim {self.dim}, {self.grid.ncells} cells "
                    f"(h = {self.h:g} m), {self.particles.global_size} particles "
                    f"({self.shape_name}, {self.material.name}), {self.comm.getSize()} ranks")
        if self.writer and self.restarted:
            self.writer.resume(self.step_count)
        self._check_start()
        self._write_output()
        self._energy_row(open_file=not self.restarted)
        loop_start = None
        t_wall0, t_sim0 = wallclock.perf_counter(), self.time
        self.first_step_began = wallclock.time()
        last_line = t_wall0
        try:
            while self.time < self.final_time * (1 - 1e-14) and self.step_count < self.max_steps:
                if self.step_count == self.run_start[1] + 1:  # the first step compiled the JIT
                    self.mpi.Barrier()
                    loop_start = (wallclock.perf_counter(), self.step_count)
                    self.first_step_time = loop_start[0] - self.setup_end
                    self.timers.counting = True
                self.case.before_step(self, self.time)
                dt = self.stepper.next_dt(self, self.final_time - self.time)
                self.case.body_force(self, self.time)
                self.stepper.step(self, dt, self.step_count, self.time)
                self.time += dt
                self.step_count += 1
                with self.timers("Migration"):
                    self.particles.handle_outside(self.grid, self.outside, self.step_count,
                                                  self.time)
                    self.migrated += self.particles.migrate(self.grid)
                self.case.after_step(self, self.time)
                if self.balance.due(self.step_count):
                    with self.timers("Balance"):
                        self.balance.maybe_rebalance(self)
                if self.energy_every and self.step_count % self.energy_every == 0:
                    self._energy_row()
                line = bool(self.monitor_every and self.step_count % self.monitor_every == 0)
                if self.monitor_seconds > 0:  # rank 0's clock decides, for every rank
                    now = wallclock.perf_counter()
                    line = self.mpi.bcast(line or now - last_line >= self.monitor_seconds)
                if line:
                    self._progress(dt, t_wall0, t_sim0)
                    last_line = wallclock.perf_counter()
                if self.output_interval and self.step_count % self.output_interval == 0:
                    self._write_output()
                if self.checkpoint_every and self.step_count % self.checkpoint_every == 0:
                    self.write_checkpoint()
                # the signal any rank got (mpiexec forwards it to the ranks one by one):
                # every rank then stops, and ends the same way
                if self.stop_flag is not None and self.mpi.allreduce(int(self.stop_flag[0]),
                                                                     op=_max()):
                    self.stop_signal = self.mpi.allreduce(int(self.stop_flag[0]), op=_max())
                    return self._finish(t0, loop_start, "interrupted",
                                        f"interrupted by a signal at step {self.step_count}, "
                                        f"t = {self.time:.6g} s")
        except UserError as err:
            # a run that stops after set-up still leaves its summary (collective: the
            # errors that stop a run are raised on every rank)
            self._finish(t0, loop_start, "failed", str(err))
            raise
        return self._finish(t0, loop_start, "finished")

    # attributes of the run as a whole that a rebuild keeps (the rest is set up anew)
    _KEPT = ("timers", "balance", "run_start", "setup_end", "setup_time", "first_step_began",
             "first_step_time", "stop_flag", "stop_signal", "restarted", "continuing",
             "new_stage")

    def rebuild(self, ownership):
        """Set this run up again on a grid with other ownership ranges (a rebalance): the
        same set-up code as at the start, restored from every rank's own state in memory
        as from a checkpoint, the particles then migrated to their new owners.  The objects
        built for the new set-up refer to this simulation.  Collective."""
        from petscmpm import balance
        from petscmpm.io import checkpoint

        self.run_state["ownership"] = balance.encode(ownership)
        state = checkpoint.local_state(self)
        kept = {k: self.__dict__[k] for k in self._KEPT if k in self.__dict__}
        new = Simulation(self.reader, self.comm, handoff=state, ownership=ownership)
        if self.writer is not None:
            new.writer.adopt(self.writer)
        self.__dict__.update(new.__dict__)
        self.__dict__.update(kept)
        new.__dict__ = self.__dict__  # what holds ``new`` (writer, couplings) sees this run

    def _check_start(self):
        """What would make the run finish without doing anything meaningful: a wave speed
        that is not finite (E or density out of any range), or a mass tolerance that leaves
        no grid node active.  Collective."""
        c = self.material.wave_speed()
        if not (np.isfinite(c) and c > 0):
            E = getattr(self.material, "E", float("nan"))
            rho = getattr(self.material, "density", float("nan"))
            raise UserError(f"option -mpm_E: value {E:g} is not allowed with -mpm_density "
                            f"{rho:g}; the P-wave speed {c:g} m/s is not a positive finite "
                            "number")
        if hasattr(self.stepper, "stable_dt") and self.final_time > self.time:
            dt = self.stepper.next_dt(self, self.final_time - self.time)
            steps = (self.final_time - self.time) / dt
            if steps > self.max_steps and not self.max_steps_given:
                raise UserError(f"option -mpm_final_time: value {self.final_time:g} is not "
                                f"allowed; at dt = {dt:.3g} s it needs {steps:.3g} steps, more "
                                f"than -mpm_max_steps {self.max_steps} (check -mpm_E, "
                                "-mpm_h and -mpm_dt)")
        m = self.map_to_grid()[:, 0]
        heaviest = self.mpi.allreduce(float(m.max(initial=0.0)), op=_max())
        if self.particles.global_size and heaviest <= self.mass_tol:
            raise UserError(f"option -mpm_mass_tol: value {self.mass_tol_fraction:g} is not "
                            f"allowed; it leaves no grid node active (heaviest node "
                            f"{heaviest:.3g} kg, tolerance {self.mass_tol:.3g} kg)")

    def starts_csv(self, path):
        """Whether rank 0 writes ``path``'s header: a fresh run does, and so does a continued
        one (restart, later stage) whose file is missing or empty; otherwise it appends."""
        return self.mpi.rank == 0 and (not self.continuing or not os.path.exists(path)
                                       or os.path.getsize(path) == 0)

    def check_paths(self, paths):
        """Every output file can be written: its folder exists (made if missing) and takes a
        file of that name.  Checked on rank 0, which writes them, and told to every rank
        before the first step (a bad path found at the end would lose the run, or hang
        the ranks that do not write)."""
        why = None
        if self.mpi.rank == 0:
            for opt, path in paths.items():
                if not path:
                    continue
                folder = os.path.dirname(os.path.abspath(path))
                try:
                    os.makedirs(folder, exist_ok=True)
                    probe = os.path.join(folder, f".petscmpm-probe-{os.getpid()}")
                    with open(probe, "w"):
                        pass
                    os.remove(probe)
                    if len(os.path.basename(path)) > 255:
                        raise OSError(36, "file name too long")
                    if os.path.isdir(path):
                        raise OSError(21, "it is a directory")
                except OSError as e:
                    value = {"mpm_output": path[:-3], "mpm_checkpoint": path[:-5]}.get(opt, path)
                    why = (f"option -{opt}: value {value!r} is not allowed; it cannot be "
                           f"written ({e.strerror or e})")
                    break
        why = self.mpi.bcast(why)
        if why:
            raise UserError(why)

    def _progress(self, dt, t_wall0, t_sim0):
        """The progress line: step, time, share of the final time, wall rate, ETA, energies
        (E_total = E_kin + E_strain - W_ext: constant in a conservative run)."""
        e = self.energies()
        wall = wallclock.perf_counter() - t_wall0
        rate = (self.time - t_sim0) / wall if wall > 0 else 0.0
        eta = (self.final_time - self.time) / rate if rate > 0 else float("inf")
        done = 100.0 * self.time / self.final_time
        self._print(f"step {self.step_count:7d}  t {self.time:.6e}  ({done:5.1f} %)  dt "
                    f"{dt:.4e}  rate {rate:.3g} s/s  ETA {_hms(eta)}  E_kin {e['kinetic']:.6e}  "
                    f"E_strain {e['strain']:.6e}  W_ext {e['external_work']:.6e}  "
                    f"E_total {e['total']:.6e}")

    def _startup(self):
        """Start-up phases [s] of rank 0 up to the end of the first step (numba loads or
        compiles the step's kernels there): Python, PETSc init and imports (measured by
        petscmpm.__main__; absent when the simulation is built from Python), set-up
        (options, grid, seeding, the material's first kernels), the first step (with the
        initial output)."""
        out = dict(self.reader.startup)
        out.update(setup=self.setup_time, first_step=getattr(self, "first_step_time", 0.0))
        out["total"] = sum(out.values())
        # when the first step began (epoch seconds): tools/startup.py times it from mpiexec
        out["first_step_began_unix"] = self.first_step_began
        return out

    def _finish(self, t0, loop_start, status, reason=None):
        """Final output, checkpoint and the summary (also after a failure)."""
        self.mpi.Barrier()
        t_end = wallclock.perf_counter()
        self.timers.counting = False
        # after a failure the state may be non-finite or outside the grid: summary only; an
        # interrupted run stopped at a step boundary and keeps its output and checkpoint
        whole = status in ("finished", "interrupted")
        if whole and (not self.output_interval or self.step_count % self.output_interval):
            self._write_output()
        if whole and self.checkpoint_stem and (
                not self.checkpoint_every or self.step_count % self.checkpoint_every):
            self.write_checkpoint()
        if loop_start is None:
            loop_start = (t0, self.run_start[1])
        loop_steps = self.step_count - loop_start[1]
        loop_time = max(t_end - loop_start[0], 1e-30)
        self.summary = {
            "status": status,
            "case": self.case_name,
            "ranks": self.comm.getSize(),
            "dim": self.dim,
            "h": self.h,
            "ppc": self.ppc,
            "shape": self.shape_name,
            "geometry": self.geometry.name,
            "material": self.material.describe(),
            "stepper": self.stepper.name,
            "time_integration": self.stepper.describe(),
            "filter": self.filter.describe() if self.filter else {"filter": "none"},
            "particles": self.particles.global_size,
            "particles_deleted": self.particles.deleted,
            "cells": self.grid.cell_count,
            "steps": self.step_count,
            "final_time": self.time,
            "wall_time_s": wallclock.perf_counter() - t0,
            "setup_time_s": self.setup_time,
            "startup_s": self._startup(),
            "loop_time_s": loop_time,
            "particle_steps_per_s": self.particles.global_size * loop_steps / loop_time,
            "phase_time_s": {k: self.mpi.allreduce(v, op=_max()) for k, v in
                             self.timers.seconds.items()},
            # the least-loaded rank's: max / min is the phase's work imbalance
            "phase_time_min_s": {k: self.mpi.allreduce(v, op=_min()) for k, v in
                                 self.timers.seconds.items()},
            "particle_field_bytes": self.particles.field_bytes(),
            # the process's peak resident memory, largest over the ranks (getrusage: KiB)
            "peak_rss_mib_per_rank": self.mpi.allreduce(
                resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, op=_max()),
            # and the resident memory now (the stepping's, without the set-up's transients)
            "rss_mib_per_rank": self.mpi.allreduce(_resident_mib(), op=_max()),
            "energy": self.energies(),
            "momentum": self.momenta(),
        }
        if self.balance.interval:
            self.summary["balance"] = self.balance.summary()
        if reason is not None:
            self.summary["reason"] = reason
        if self.writer is not None:
            self.writer.mark(status, reason)
        t_err = wallclock.perf_counter()
        errors = self.case.errors(self, self.time) if status == "finished" else None
        if errors is not None:
            self.summary["errors"] = errors
            self.summary["errors_time_s"] = wallclock.perf_counter() - t_err
        self.summary.update(self.case.summary(self))
        if self.summary_file and self.mpi.rank == 0:
            with open(self.summary_file, "w") as fh:
                json.dump(self.summary, fh, indent=2)
        if status == "interrupted":
            self._print(f"petscmpm: {reason}; summary"
                        + (f" {self.summary_file}" if self.summary_file else " not asked for")
                        + (f", checkpoint {self.checkpoint_stem}-{self.step_count}.h5"
                           if self.checkpoint_stem else ""))
        if status != "finished":
            return self.summary
        self._print(f"petscmpm: done, {self.step_count} steps to t = {self.time:.6g} s in "
                    f"{self.summary['wall_time_s']:.3f} s "
                    f"({self.summary['particle_steps_per_s']:.3e} particle-steps/s)"
                    + (f"; errors {errors}" if errors else "")
                    + (f"; output {self.writer.stem}.xdmf" if self.writer else ""))
        return self.summary

    def write_checkpoint(self):
        from petscmpm.io import checkpoint

        with self.timers("Output"):
            return checkpoint.write(self, self.checkpoint_stem,
                                    per_rank=self.output_layout == "per_rank")

    def _energy_row(self, open_file=False):
        """One row of the energy/momentum time series (collective; rank 0 writes).  A
        continued run keeps the rows before its first step and appends."""
        if not self.energy_file:
            return
        if not open_file and self.restarted and self.step_count == self.run_start[1]:
            _truncate_csv(self.energy_file, self.step_count, self.mpi)
        e, p = self.energies(), self.momenta()
        if self.mpi.rank != 0:
            return
        cols = ["step", "time", "kinetic", "strain", "external_work", "total"]
        cols += [f"momentum_{c}" for c in "xy"[: self.dim]] + (["angular"] if "angular" in p
                                                                  else [])
        vals = [self.step_count, self.time, e["kinetic"], e["strain"], e["external_work"],
                e["total"], *p["linear"], *([p["angular"]] if "angular" in p else [])]
        with open(self.energy_file, "w" if open_file else "a") as fh:
            if open_file:
                fh.write(",".join(cols) + "\n")
            fh.write(",".join(repr(float(v)) for v in vals) + "\n")

    def _write_output(self):
        if self.writer:
            with self.timers("Output"):
                self.writer.write(self.step_count, self.time)

    def _print(self, msg):
        PETSc.Sys.Print(msg, comm=self.comm)

    log = _print


def _hms(seconds):
    """h:mm:ss of a duration (or '-' when unknown)."""
    if not np.isfinite(seconds):
        return "-"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _truncate_csv(path, step, mpi):
    """Keep the header and the rows of steps before ``step`` (rank 0)."""
    import os

    if mpi.rank != 0 or not os.path.isfile(path):
        return
    with open(path) as fh:
        lines = fh.readlines()
    keep = lines[:1] + [ln for ln in lines[1:] if float(ln.split(",", 1)[0]) < step]
    with open(path, "w") as fh:
        fh.writelines(keep)


def _kept_ownership(mpi, handoff, restart, lo, hi, h, stencil):
    """The ownership ranges a balanced run recorded (``run_state["ownership"]``) in the
    state a stage hands on or the checkpoint a restart reads, if they fit this grid and
    rank count; else None (PETSc's split).  Collective."""
    from petscmpm import balance

    text = ""
    if handoff is not None and mpi.rank == 0:
        text = handoff.get("run", {}).get("ownership", "")
    elif handoff is None and restart:
        from petscmpm.io import checkpoint

        text = checkpoint.run_scalars(restart, mpi).get("ownership", "")
    text = mpi.bcast(text, root=0)
    nodes = [int(round((b - a) / h)) + 1 for a, b in zip(lo, hi, strict=True)]
    return balance.decode(text, nodes, mpi.size, stencil)


def _check_memory(lo, hi, h, ppc, dim):
    """Refuse a grid that cannot fit in this machine's memory before allocating it: about
    1 kB per node (grid vectors of several layouts, ghosts, the Jacobian's row) and 1 kB per
    particle (its fields and shape cache), at most ppc^dim particles per cell."""
    span = (np.asarray(hi, float) - np.asarray(lo, float)) / h
    if not np.all(np.isfinite(span)):
        return
    nodes = float(np.prod(np.floor(span) + 1))
    parts = float(np.prod(np.floor(span))) * ppc ** dim
    need = 1e3 * (nodes + parts)
    try:
        have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):
        return
    if need > have:
        raise UserError(f"option -mpm_h: value {h:g} is not allowed; {nodes:.3g} grid nodes and "
                        f"up to {parts:.3g} particles need about {need / 2**30:.3g} GiB, more "
                        f"than this machine's {have / 2**30:.3g} GiB")


def _max():
    from mpi4py import MPI

    return MPI.MAX


def _min():
    from mpi4py import MPI

    return MPI.MIN
