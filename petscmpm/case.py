"""What a scene (a case in ``cases/``) tells the simulation.

A case declares its own options under its own prefix, the domain, the boundary conditions
it implies, the region to seed, the particle fields it needs, the initial state, a body
force (for manufactured solutions) and, where it has one, the exact solution's error norms.
Defaults here describe an empty box with nothing special.
"""

from __future__ import annotations


class Case:
    name = ""
    prefix = ""            # the case's option prefix, e.g. "mms_"
    shape_options = ()     # its options that set the domain or the seeded region
    dims = (1, 2)          # supported dimensions
    default_material = "linear_elastic"

    def __init__(self, reader, dim):
        self.dim = dim

    @staticmethod
    def read_options(reader, options):
        """Declare ``options`` and return their values in the same order."""
        reader.declare(*options)
        return tuple(reader.get(o.name) for o in options)

    def domain(self):
        """(lo, hi) corners of the grid box."""
        return (0.0,) * self.dim, (1.0,) * self.dim

    def boundary_conditions(self) -> dict:
        """Face -> 'free'|'roller'|'fixed'; -mpm_bc_<face> overrides."""
        return {}

    def material_parameters(self) -> dict:
        """Material constants the case fixes through its own options (E, nu, density)."""
        return {}

    def gravity(self):
        """Gravity vector the case fixes through its own options, or None (-mpm_gravity)."""
        return None

    def region(self):
        """Vectorised predicate X (n, dim) -> bool of the seeded region, or None for all."""
        return None

    def seed_points(self, h, ppc):
        """(X (n, dim), volumes (n,)[, domain half vectors (n, dim, dim), columns r_k]) to
        seed instead of k^dim particles per cell, or None."""
        return None

    def fields(self):
        """Extra particle fields (name, block size, dtype) the case needs."""
        return []

    def material_set(self):
        """A material per body (``MaterialSet``), or None: one material from -mpm_material."""
        return None

    def seed(self, sim):
        """Seed the particles itself and return their domain half vectors (n, dim, dim) or
        None; NotImplemented leaves the seeding to ``region`` / ``seed_points``."""
        return NotImplemented

    def rigid_bodies(self):
        """Rigid bodies in contact with the material (``petscmpm.rigid.RigidBody``)."""
        return []

    def after_setup(self, sim):
        """Once particles and materials hold their initial state (initial stress, ...)."""

    def before_step(self, sim, time):
        """Before the step that starts at ``time`` (excavations, ...)."""

    def summary(self, sim) -> dict:
        """Entries the case adds to the run summary."""
        return {}

    def state(self) -> dict:
        """Scalars a checkpoint keeps so that a continued run behaves as an uninterrupted one."""
        return {}

    def restore_state(self, state):
        """Take back what ``state`` gave (restart, next stage)."""

    def adopt(self, sim, missing):
        """After a restore that lacked the particle fields ``missing``: set the case's."""

    def initialize(self, sim):
        """Set the initial particle state (velocity, F, ...)."""

    def body_force(self, sim, time):
        """Fill the 'body_force' field (body acceleration) at ``time``, if the case has one."""

    def after_step(self, sim, time):
        """Observe the state after a completed step (records, histories)."""

    def errors(self, sim, time):
        """Dict of error norms against the exact solution at ``time``, or None."""
        return None
