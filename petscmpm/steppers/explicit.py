"""Explicit steppers: symplectic Euler ("explicit") and generalized-alpha ("genalpha").

Both share the residual assembly and offer every stress-update order and (explicit only)
every velocity update:

* orders (Sulsky et al. 1995; Bardenhagen 2002; seed §2.3.3): ``usl`` updates the stress
  with the new grid velocity, ``usf`` with the grid velocity mapped at the start of the
  step (before the forces), ``musl`` with the grid velocity re-mapped from the updated
  particle velocities;
* velocity updates (seed §2.3.4, eq. 14, 53-57): ``flip``, ``pic``, ``blend``
  (``-mpm_flip_fraction``), ``apic`` (Jiang et al. 2015) and ``xpic`` (XPIC(m),
  Hammerquist & Nairn 2017); ``-mpm_projection gradient`` adds the particle velocity
  gradient to the P2G velocity projection (seed eq. 50, Wallstedt & Guilkey 2007);
* ``genalpha``: the explicit generalized-alpha scheme of Hulbert & Chung (1996) in the
  particle form of seed eq. 89-96, with particle accelerations.
"""

from __future__ import annotations

import math
from contextlib import nullcontext

import numba as nb
import numpy as np

from petscmpm import fused, fused3d, transfer
from petscmpm.errors import BlowUpError, UserError
from petscmpm.ghosts import GhostExchange
from petscmpm.options import Option
from petscmpm.particles import REAL
from petscmpm.steppers.genalpha_params import genalpha_parameters

OPTIONS = (
    Option("mpm_dt", "real", 0.0, "fixed time step [s]; 0 = CFL-controlled (-mpm_cfl)",
           minimum=0.0),
    Option("mpm_cfl", "real", 0.5, "Courant number: dt = cfl h / (c + |v|_max)",
           minimum=0.0, maximum=1.0, strict_min=True),
    Option("mpm_cfl_velocity", "bool", True,
           "add the largest particle speed to the wave speed in the CFL time step"),
    Option("mpm_cfl_density", "choice", "initial",
           "density in the wave speed of the time step and of its check: initial (rho_0: "
           "c = sqrt((lambda + 2 mu)/rho_0), the seed's) or current (rho_0/J: c sqrt(J_max), "
           "J_max = max det F; stable where particles dilate, e.g. torn debris)",
           choices=("initial", "current")),
    Option("mpm_scheme", "choice", "usl", "stress-update order", choices=("usl", "usf", "musl")),
    Option("mpm_velocity_update", "choice", "flip", "particle velocity update (explicit)",
           choices=("flip", "pic", "blend", "apic", "xpic")),
    Option("mpm_flip_fraction", "real", 0.99, "FLIP share of the blend update",
           minimum=0.0, maximum=1.0),
    Option("mpm_xpic_order", "int", 2, "order m of XPIC(m)", minimum=1, maximum=10),
    Option("mpm_projection", "choice", "lumped", "P2G velocity projection: lumped, "
           "enhanced by the particle velocity gradient (seed eq. 50), or the improved moving "
           "least-squares fit (seed eq. 133-140; with cpdi1/cpdi2 it is CPLS)",
           choices=("lumped", "gradient", "imls")),
    Option("mpm_antilocking", "choice", "none", "volumetric anti-locking (seed eq. 58-59): "
           "replace each particle's volumetric strain rate by its cell's mass-weighted mean "
           "(cell) or by its nodal projection (node)", choices=("none", "cell", "node")),
    Option("mpm_damping", "real", 0.0, "mass-proportional damping coefficient zeta [1/s]: "
           "a = R/m - zeta v (dynamic relaxation towards a steady state)", minimum=0.0),
    Option("mpm_local_damping", "real", 0.0, "local (non-viscous) damping factor alpha of "
           "Cundall (1987): a = (R - alpha |R| sign v)/m per component; it vanishes in steady "
           "motion, so a quasi-static plateau carries no viscous drag (FLAC's 0.8)",
           minimum=0.0, maximum=1.0),
    Option("mpm_genalpha_rho_b", "real", 0.818, "generalized-alpha spectral radius at the "
           "bifurcation limit (1 = no algorithmic damping)", minimum=0.0, maximum=1.0),
    Option("mpm_genalpha_strain", "choice", "displacement", "generalized-alpha strain "
           "increment: the Newmark displacement increment (consistent, energy-conserving for "
           "rho_b = 1) or dt v^{n+1} as seed eq. 94-96 with USL (first-order dissipative)",
           choices=("displacement", "velocity")),
    Option("mpm_genalpha_force", "bool", False, "run generalized-alpha with a dt above its "
           "stability limit Omega_s h / (2 c)"),
    Option("mpm_fused_kernels", "bool", True, "evaluate the tensor-product shape functions "
           "(linear, ugimp, cpgimp, bspline2/3) inside P2G and G2P instead of a per-step "
           "cache, in 2D USL runs with the lumped projection and no anti-locking, filter, "
           "axisymmetry or field per body (petscmpm.fused; the same results, faster)"),
)


# ---------------------------------------------------------------- grid kernels
@nb.njit(cache=True)
def grid_update_euler(g, o_fext, mask, vbc, resid, dt, mtol, zeta, local, out):
    """Symplectic Euler on the grid (seed eq. 9-10): a = R/m, v^{n+1} = v^n + dt a, with
    the damping a -= zeta v (viscous) and a -= local |R| sign(v) / m (Cundall's local).

    ``out`` (nodes, 3 dim) = [v^{n+1}, a, v^n], all with the BC mask applied (constrained
    components take the prescribed velocity ``vbc``, zero where fixed).  Returns the work
    of the external forces over the step, dt f_ext . (v^n + v^{n+1}) / 2.
    """
    dim = resid.shape[1]
    work = 0.0
    for i in range(g.shape[0]):
        m = g[i, 0]
        if m > mtol:
            for a in range(dim):
                vo = g[i, 1 + a] / m * mask[i, a] + vbc[i, a]
                r = resid[i, a]
                acc = ((r - local * abs(r) * np.sign(vo)) / m - zeta * vo) * mask[i, a]
                vn = vo + dt * acc
                out[i, a] = vn
                out[i, dim + a] = acc
                out[i, 2 * dim + a] = vo
                work += 0.5 * dt * g[i, o_fext + a] * (vo + vn)
        else:
            for a in range(3 * dim):
                out[i, a] = 0.0
    return work


@nb.njit(cache=True)
def grid_update_genalpha(g, o_fext, mask, vbc, resid, dt, mtol, zeta, local, alpha_m, beta,
                         gamma, out):
    """Nodal generalized-alpha update (seed eq. 91-93).

    g holds [m, m v_p, m a_p, f_int, f_ext]; a^{n+1-alpha_m} = R/m, a^{n+1} =
    (a^{n+1-alpha_m} - alpha_m a^n)/(1 - alpha_m), v^{n+1} = v^n + dt((1-gamma) a^n +
    gamma a^{n+1}).  ``out`` (nodes, 5 dim) = [v^{n+1}, a^{n+1}, v^n, a^n, du/dt] where
    du/dt = v^n + dt((1/2 - beta) a^n + beta a^{n+1}) is the displacement increment of the
    Newmark position update (eq. 95) over dt: the strain increment must use it, not
    v^{n+1}, or the scheme loses energy at first order in dt.
    """
    dim = resid.shape[1]
    work = 0.0
    for i in range(g.shape[0]):
        m = g[i, 0]
        if m > mtol:
            for a in range(dim):
                vo = g[i, 1 + a] / m * mask[i, a] + vbc[i, a]
                ao = g[i, 1 + dim + a] / m * mask[i, a]
                r = resid[i, a]
                amid = ((r - local * abs(r) * np.sign(vo)) / m - zeta * vo) * mask[i, a]
                an = (amid - alpha_m * ao) / (1.0 - alpha_m)
                vn = vo + dt * ((1.0 - gamma) * ao + gamma * an)
                out[i, a] = vn
                out[i, dim + a] = an
                out[i, 2 * dim + a] = vo
                out[i, 3 * dim + a] = ao
                out[i, 4 * dim + a] = vo + dt * ((0.5 - beta) * ao + beta * an)
                work += 0.5 * dt * g[i, o_fext + a] * (vo + vn)
        else:
            for a in range(5 * dim):
                out[i, a] = 0.0
    return work


@nb.njit(cache=True)
def grid_velocity(g, mask, vbc, mtol, out):
    """v_i = (m v)_i / m_i with the BC mask and prescribed velocities, zero on empty nodes
    (MUSL, USF, XPIC)."""
    dim = out.shape[1]
    for i in range(g.shape[0]):
        m = g[i, 0]
        for a in range(dim):
            out[i, a] = g[i, 1 + a] / m * mask[i, a] + vbc[i, a] if m > mtol else 0.0


@nb.njit(cache=True)
def g2p_genalpha(idx, w, grid, dt, beta, gamma, x, v, acc):
    """Particle generalized-alpha update (seed eq. 94-96); grid = [v^{n+1}, a^{n+1}, v^n, a^n]."""
    n, nn = w.shape
    dim = x.shape[1]
    for p in range(n):
        for a in range(dim):
            sv = 0.0
            sao = 0.0
            san = 0.0
            for k in range(nn):
                i = idx[p, k]
                sv += w[p, k] * grid[i, 2 * dim + a]
                san += w[p, k] * grid[i, dim + a]
                sao += w[p, k] * grid[i, 3 * dim + a]
            v[p, a] += dt * ((1.0 - gamma) * sao + gamma * san)
            x[p, a] += dt * sv + dt * dt * ((0.5 - beta) * sao + beta * san)
            acc[p, a] = san


@nb.njit(cache=True)
def xpic_particle_update(idx, w, grid, vstar, dt, x, v):
    """XPIC(m) particle update (seed eq. 54-55): grid = [v^{L+}, a, v^L], vstar = S V*.

    v_p^{n+1} = v*_p + dt S a;  x_p^{n+1} = x_p + dt S v^{L+} - dt/2 (v_p^n - v*_p + dt S a).
    """
    n, nn = w.shape
    dim = x.shape[1]
    for p in range(n):
        for a in range(dim):
            sv = 0.0
            sa = 0.0
            for k in range(nn):
                i = idx[p, k]
                sv += w[p, k] * grid[i, a]
                sa += w[p, k] * grid[i, dim + a]
            x[p, a] += dt * sv - 0.5 * dt * (v[p, a] - vstar[p, a] + dt * sa)
            v[p, a] = vstar[p, a] + dt * sa


@nb.njit(cache=True)
def first_nonfinite(a):
    """Index of the first row of ``a`` holding a NaN or infinity, or -1."""
    for p in range(a.shape[0]):
        for c in range(a.shape[1]):
            if not np.isfinite(a[p, c]):
                return p
    return -1


@nb.njit(cache=True)
def speed_check(v):
    """(index of the first non-finite velocity or -1, max speed, index of the fastest)."""
    bad = -1
    vmax = 0.0
    imax = 0
    for p in range(v.shape[0]):
        s = 0.0
        for a in range(v.shape[1]):
            s += v[p, a] * v[p, a]
        if not np.isfinite(s):
            if bad < 0:
                bad = p
            continue
        if s > vmax:
            vmax = s
            imax = p
    return bad, np.sqrt(vmax), imax


class Scratch:
    """Per-particle scratch arrays grown on demand (no reallocation in steady runs)."""

    def __init__(self, width):
        self.width = width
        self._a = np.zeros((0, width))

    def get(self, n):
        if self._a.shape[0] < n:
            self._a = np.zeros((int(n * 1.25) + 16, self.width))
        return self._a[:n]


def current_dilation(sim):
    """max(1, max_p J_p) over all ranks: the material's dilation of the wave speed (det F,
    the in-plane one; an opened tension gap's elastic part).  Collective."""
    from mpi4py import MPI

    local = sim.material.wave_dilation(sim.particles)
    return max(1.0, sim.mpi.allreduce(local, op=MPI.MAX))


def step_dilation(sim):
    """This rank's J_max of the step for the next time step: the P2G's max det F, or the
    material's own measure where it has one (``dilation_model``: an extra pass)."""
    if sim.material.dilation_model:
        return sim.material.wave_dilation(sim.particles)
    return sim.assembly.jmax


def _fused_material(material, shape_name, apic):
    """The run's one plane-strain linear-elastic material (a scene's single body's) that
    the fused G2P updates in its own pass, or None.  Only the linear hat's G2P without
    B_p (fused_linear) takes it: measured on AMD EPYC (docs/performance.md), the update in
    the pass is faster there (1.58e7 against 1.52e7 particle-steps/s at 1e6 particles) and
    slower in the 9- and 16-node stencils' kernels (B-splines, GIMP) and for the
    neo-Hookean solid (its logarithm; B-spline APIC 6.9e6 against 7.3e6)."""
    from petscmpm.materials.linear_elastic import LinearElastic

    mats = list(material) if hasattr(material, "materials") else [material]
    if shape_name != "linear" or apic or len(mats) != 1 or type(mats[0]) is not LinearElastic \
            or mats[0].hoop or mats[0].dim != 2:
        return None
    return mats[0]


# ------------------------------------------------------------------- stepper
class ExplicitStepper:
    """Symplectic-Euler explicit MPM with a choice of order and velocity update."""

    name = "explicit"
    dims = (1, 2, 3)  # -mpm_dim values (petscmpm.dimensions)
    uses_solver = False
    genalpha = False
    couplings = True  # applies sim.couplings (walls, rigid bodies) after the grid update

    def __init__(self, reader, sim):
        reader.declare(*OPTIONS)
        self.grid = grid = sim.grid
        dim = grid.dim
        self.fixed_dt = reader.get("mpm_dt")
        # a fixed step leaves the Courant number meaningless: unread, it is an error
        self.cfl = reader.get("mpm_cfl") if self.fixed_dt <= 0 else None
        self.cfl_velocity = reader.get("mpm_cfl_velocity") if self.fixed_dt <= 0 else False
        self.cfl_density = reader.get("mpm_cfl_density")
        self.scheme = reader.get("mpm_scheme")
        self.damping = reader.get("mpm_damping")
        self.local_damping = reader.get("mpm_local_damping")
        self.projection = reader.get("mpm_projection")
        self._read_update(reader)
        self.antilocking = None
        if reader.get("mpm_antilocking") != "none":
            from petscmpm.antilocking import AntiLocking

            self.antilocking = AntiLocking(reader.get("mpm_antilocking"), grid)
            if self.antilocking.kind == "node" and sim.material.dilation_model:
                # measured on the Sainte-Monique scene (docs/sainte_monique.md): the nodal
                # average closes a particle's gap with its neighbours' rates, the
                # kinetic energy grows 1e3-fold in 6 s (stable with cell or none)
                raise UserError("option -mpm_tresca_tension_gap: value true is not allowed "
                                "with -mpm_antilocking node (the nodal volumetric average "
                                "and the gap create energy); use -mpm_antilocking cell or "
                                "none")
        self.imls = None
        if self.projection == "imls" and (self.update == "xpic" or self.genalpha):
            what = "-mpm_stepper genalpha" if self.genalpha else "-mpm_velocity_update xpic"
            raise UserError(f"option -mpm_projection: value 'imls' is not allowed with {what} "
                            "(its extra projections are lumped); use the explicit stepper "
                            "with flip, pic or blend")
        if self.projection == "imls":
            from petscmpm.imls import IMLSProjection

            self.imls = IMLSProjection(reader, grid)
        nown = int(np.prod(grid.owned_shape))
        # grid rows: one per node, or B per node with one velocity field per body
        # (petscmpm.multifield; the BC mask is then refreshed per step from the grid's)
        self.layout = sim.field_layout
        B = self.layout.count
        self.mask = self.layout.rows(grid.bc_mask.reshape(nown, dim))  # views with one field
        self.vbc = self.layout.rows(grid.bc_velocity.reshape(nown, dim))
        self.no_mask = np.ones_like(self.mask)  # for projected scalars (anti-locking)
        self.no_vbc = np.zeros_like(self.mask)
        self.resid = np.zeros((nown * B, dim))
        self.ncol = 5 if self.genalpha else 3
        self.strain_col = 4 * dim if self.genalpha else 0  # grid rate the USL strain uses
        dm = grid.dm_with_dof(self.ncol * dim * B)
        self.out_glob, self.out_loc = dm.createGlobalVec(), dm.createLocalVec()
        self.out_exchange = GhostExchange(dm, self.out_loc, self.out_glob)
        self.dm_out = dm
        self.dm_vel = grid.dm_with_dof(dim * B)
        self.vel_glob, self.vel_loc = self.dm_vel.createGlobalVec(), self.dm_vel.createLocalVec()
        self.geometry = sim.geometry
        self.couplings_list = sim.couplings
        # the velocity gradient, with its out-of-plane (hoop) entry L_tt in an axisymmetric run
        self.L = Scratch(dim * dim + int(sim.geometry.hoop))
        self._no_l = np.zeros((0, dim * dim))
        self._fused_l = False
        self.tmp = Scratch(dim)
        self.vmax = 0.0
        self.dilation = None  # max_p det F_p (>= 1) of the last step: wave_speed
        self.external_work = 0.0  # this rank's share, summed in energies()
        self.started = False
        self.fused_option = reader.get("mpm_fused_kernels")
        self.fused = None  # the shape's fused (P2G, G2P) kernels, () if none: fused_for
        self.fused_material = None  # the linear-elastic material the fused G2P updates

    def _read_update(self, reader):
        self.update = reader.get("mpm_velocity_update")
        self.flip = {"flip": 1.0, "pic": 0.0, "apic": 0.0}.get(self.update)
        if self.update == "blend":
            self.flip = reader.get("mpm_flip_fraction")
        if self.update == "xpic":
            self.xpic_order = reader.get("mpm_xpic_order")
        if self.update == "apic" and self.projection != "lumped":
            raise UserError(f"option -mpm_projection: value '{self.projection}' is not "
                            "allowed with -mpm_velocity_update apic; APIC carries its own "
                            "affine field")

    # -------------------------------------------------------- declarations
    def fields(self):
        """Particle fields this stepper needs besides the core ones."""
        dim = self.grid.dim
        out = []
        if self.update == "apic":
            out.append(("B", dim * dim, REAL))  # APIC affine moment B_p (eq. 52)
        if self.projection in ("gradient", "imls"):
            out.append(("Lp", dim * dim, REAL))  # last velocity gradient (eq. 50, 138)
        return out

    p2g_vectors = ("v",)

    def affine_field(self):
        return "B" if self.update == "apic" else "Lp" if self.projection == "gradient" else None

    def affine_kind(self, shape):
        if self.update != "apic":
            return transfer.AFFINE_GIVEN
        return transfer.AFFINE_APIC_GRADIENT if shape.name == "linear" else transfer.AFFINE_APIC

    def describe(self):
        d = {"stepper": self.name, "scheme": self.scheme, "projection": self.projection,
             "antilocking": self.antilocking.kind if self.antilocking else "none"}
        if not self.genalpha:
            d["velocity_update"] = self.update
        return d

    # ------------------------------------------------------------------ dt
    def stability_limit(self):
        """Omega_s of the scheme: dt_crit = Omega_s h / (2 c) for lumped linear elements."""
        return 2.0

    def wave_speed(self, sim):
        """The P-wave speed of the time step and of its check: the material's undeformed
        sqrt((lambda + 2 mu)/rho_0), or (-mpm_cfl_density current) that times sqrt(J_max),
        J_max = max_p det F_p >= 1 over all ranks at the last P2G (rho = rho_0 / J: a
        dilated particle is lighter for the same moduli; with rho_0 a debris particle
        dilated 57-fold at Sainte-Monique ran at Courant number 3 and diverged,
        docs/sainte_monique.md).  sqrt(J_max) is rounded up to a multiple of 1/1024 above
        1 (at most 0.1 % on the time step), so that det F's round-off differences between
        rank layouts leave the time steps alike."""
        c = sim.material.wave_speed()
        if self.cfl_density == "initial":
            return c
        root = math.sqrt(self.dilation or 1.0)
        return c * (1.0 + max(0.0, math.ceil((root - 1.0) * 1024.0 - 1e-6)) / 1024.0)

    def stable_dt(self, sim):
        speed = self.wave_speed(sim) + (self.vmax if self.cfl_velocity else 0.0)
        return self.cfl * 0.5 * self.stability_limit() * sim.grid.h / speed

    def next_dt(self, sim, remaining):
        if self.dilation is None and self.cfl_density == "current":  # a run's first step
            self.dilation = current_dilation(sim)  # J_max of the initial state
        dt = self.fixed_dt if self.fixed_dt > 0 else self.stable_dt(sim)
        if dt >= remaining * (1 - 1e-12):
            return remaining
        nleft = int(np.ceil(remaining / dt - 1e-9))
        return remaining / nleft if self.fixed_dt > 0 else dt

    # ---------------------------------------------------------------- step
    def _affine(self, views):
        name = self.affine_field()
        return views[name] if name else None

    @staticmethod
    def grid_stencil(reader, shape):
        """Ghost width the stepper needs beyond the shape's (the IMLS fit's support)."""
        reader.declare(*OPTIONS)
        if reader.get("mpm_projection") != "imls":
            return 0
        from petscmpm.imls import IMLSProjection

        return IMLSProjection.stencil_width(shape)

    def _p2g(self, sim, parts, cache, **kw):
        """The residual assembly's P2G, its momentum replaced by the IMLS fit if chosen."""
        g = sim.assembly.assemble(parts, cache, **kw)
        if self.imls is None:
            return g
        g = sim.assembly.writable()
        self.imls.project(sim, g)
        return g

    def _ghost_velocity(self, g, sim, masked=True):
        """Grid velocity (m v)/m of P2G array g, masked (unless ``masked`` is False: a
        projected scalar), ghosted: local (nodes, dim) array."""
        mask, vbc = (self.mask, self.vbc) if masked else (self.no_mask, self.no_vbc)
        grid_velocity(g, mask, vbc, sim.mass_tol, self.vel_glob.getArray().reshape(-1, sim.dim))
        self.dm_vel.globalToLocal(self.vel_glob, self.vel_loc)
        return self.vel_loc.getArray(readonly=True).reshape(-1, sim.dim)

    def _stress_update(self, sim, cache, vloc, col, dt, have_l=False):
        """F and stress from the velocity gradient of grid column ``col`` (or the L that
        the G2P pass already formed when ``have_l``)."""
        parts = sim.particles
        L = self.L.get(parts.local_size)
        if not have_l:
            transfer.velocity_gradient(cache.idx, cache.gw, vloc, col, L)
        if self.geometry.hoop:
            self.geometry.hoop_rate(cache, vloc, col, L, sim.grid)
        if self.antilocking is not None:
            self.antilocking.apply(sim, cache, L)
        sim.material.update(parts, L, dt)
        if self.projection in ("gradient", "imls"):
            with parts.access("Lp") as Lp:
                Lp[:] = L[:, :Lp.shape[1]]

    def step(self, sim, dt, step, time):
        grid, parts, cache, timer = sim.grid, sim.particles, sim.cache, sim.timers
        n = parts.local_size
        if self.fused_for(sim):  # the plain explicit step needs no start() when fused
            self.started = True
            return self._fused_step(sim, dt, step, time)
        with timer("Shape"):
            cache.resize(n)
            with parts.access("x") as x:
                sim.shape.evaluate(grid, x, cache, sim.particles)
                if self.antilocking is not None:
                    self.antilocking.locate(sim, x)
            if self.layout.multi:
                self.layout.expand(cache, parts)
                self._refresh_bc(sim)
        if sim.filter is not None:
            with timer("Filter"):
                sim.filter.apply(sim, cache)
        if not self.started:
            self.start(sim, cache)
        affine_name = self.affine_field()
        kind = self.affine_kind(sim.shape)
        aff = parts.access(affine_name) if affine_name else nullcontext()
        with aff as affine:
            if self.scheme == "usf":  # stress first, from the grid velocity of the old state
                with timer("P2G"):
                    g = self._p2g(sim, parts, cache, mode=transfer.MASS_MOMENTUM,
                                  affine=affine, affine_kind=kind)
                    vloc = self._ghost_velocity(g, sim)
                with timer("Material"):
                    self._stress_update(sim, cache, vloc, 0, dt)
            with timer("P2G"):
                g = self._p2g(sim, parts, cache, affine=affine, affine_kind=kind)

        loc = self._grid_step(sim, g, dt, time)

        # USL with the grid's v^{n+1}: the G2P pass forms L on the way
        self._fused_l = self.scheme == "usl" and self.strain_col == 0 and not self.genalpha \
            and self.update != "xpic"
        with timer("G2P"):
            self.particle_update(sim, cache, loc, dt)
            if hasattr(sim.shape, "advect"):  # CPDI2 corners move with the grid
                sim.shape.advect(sim, loc, self.strain_col, dt)
            with parts.access("v") as v:
                bad, vmax, imax = speed_check(v)

        with timer("Material"):
            if self.scheme == "usl":
                self._stress_update(sim, cache, loc, self.strain_col, dt, self._fused_l)
            elif self.scheme == "musl":  # re-map the updated particle momentum
                g = self._p2g(sim, parts, cache, mode=transfer.MASS_MOMENTUM)
                self._stress_update(sim, cache, self._ghost_velocity(g, sim), 0, dt)
            with parts.access("stress") as stress:
                bad_stress = first_nonfinite(stress)
        self._check(sim, dt, step, time, bad, vmax, imax, bad_stress)

    def _fused_step(self, sim, dt, step, time):
        """The USL step of ``step`` with the fused kernels (petscmpm.fused): no shape cache;
        the weights are evaluated inside P2G and again inside G2P, which also forms L and
        checks the speeds."""
        grid, parts, timer = sim.grid, sim.particles, sim.timers
        g2p = self.fused[1]
        with timer("Shape"):
            param = sim.shape.param(grid, parts)  # cpGIMP: half-widths from F (else fixed)
        with timer("P2G"):
            g = self.fused_p2g(sim, param)
        loc = self._grid_step(sim, g, dt, time)
        apic = self.update == "apic"
        names = ["x", "v"] + (["B"] if apic else [])
        mat = self.fused_material
        if mat is not None:
            names += ["F", "strain", "stress"]
        L = self.L.get(parts.local_size) if mat is None else None
        with timer("G2P"), parts.access(*names) as views, \
                (mat.lame(parts) if mat else nullcontext()) as lame, \
                (mat.stress0(parts) if mat else nullcontext()) as s0:
            f = {k: fused.flat(a) for k, a in zip(names, views, strict=True)}  # flat arrays
            elastic = (lame, f["F"], f["strain"], f["stress"]) if mat else None
            prestress = fused.flat(s0) if mat is not None and s0.shape[0] else None
            home = tuple(float(c) for c in np.concatenate(parts.home_box(grid)))
            bad, vmax, imax, bad_stress, away = g2p(
                f["x"], grid.lo, grid.h, grid.ncells_array, grid.ghost_start,
                grid.ghost_size, param, fused.flat(loc), loc.shape[1], dt, self.flip, f["v"],
                None if L is None else fused.flat(L), f.get("B"), elastic, prestress, home)
        parts.positions_at_home(away)  # the migration's classification then has no pass
        if mat is None:
            with timer("Material"):
                self._stress_update(sim, None, loc, 0, dt, have_l=True)
                with parts.access("stress") as stress:
                    bad_stress = first_nonfinite(stress)
        self._check(sim, dt, step, time, bad, vmax, imax, bad_stress)

    def fused_p2g(self, sim, param):
        """The fused P2G (both blocks, the affine part of this update) with the shape's
        parameter ``param``: the owned grid array.  Collective."""
        name = self.affine_field()
        with (sim.particles.access(name) if name else nullcontext()) as affine:
            return sim.assembly.assemble_fused(sim.particles, self.fused[0], param,
                                               affine=affine,
                                               affine_kind=self.affine_kind(sim.shape))

    def _grid_step(self, sim, g, dt, time):
        """Residual, grid update and couplings on the P2G array ``g``; the ghosted local
        grid array [v^{n+1}, a, ...] the particles read."""
        dim = sim.dim
        with sim.timers("Grid update"):
            sim.assembly.residual(g, None, self.resid)
            # f_int + f_ext on owned nodes (reactions), summed over the bodies' fields
            self.node_forces = self.layout.node_sum(self.resid)
            out = self.out_glob.getArray().reshape(-1, self.ncol * dim)
            self.external_work += self.grid_update(sim, g, dt, out)
            if sim.couplings:
                self.contact(sim, g, dt, out)
                for c in sim.couplings:
                    c.finish(sim, dt, time)
            if sim.assembly.serial:  # one rank: the global layout is the ghosted one
                return self.out_glob.getArray(readonly=True).reshape(-1, self.ncol * dim)
            self.out_exchange.fill_ghosts()
            return self.out_loc.getArray(readonly=True).reshape(-1, self.ncol * dim)

    def _refresh_bc(self, sim):
        """The grid's BC mask and prescribed velocities (moving regions change them) for
        every field's row."""
        dim = sim.dim
        B = self.layout.count
        self.mask.reshape(-1, B, dim)[:] = sim.grid.bc_mask.reshape(-1, 1, dim)
        self.vbc.reshape(-1, B, dim)[:] = sim.grid.bc_velocity.reshape(-1, 1, dim)

    def fused_for(self, sim):
        """The fused (P2G, G2P) pair of this run, () when its step needs the shape cache
        (decided once)."""
        if self.fused is None:
            self.fused = self.fused_kernels(sim) or ()
        return self.fused

    def fused_kernels(self, sim):
        """The shape's fused (P2G, G2P) pair when this run's step can use it, else None."""
        if not self.fused_option or self.genalpha or sim.dim == 1 or self.scheme != "usl" \
                or self.update == "xpic" or self.projection != "lumped" \
                or self.antilocking is not None or sim.filter is not None \
                or self.layout.multi or self.geometry.hoop \
                or sim.assembly.vectors != ("v",) or type(self).step is not ExplicitStepper.step:
            return None
        self.fused_material = _fused_material(sim.material, sim.shape.name,
                                              self.update == "apic")
        if sim.dim == 3:  # the material after the pass (petscmpm.fused3d)
            return fused3d.kernels(sim.shape.name)
        return fused.kernels(sim.shape.name, self.affine_field() is not None)

    def start(self, sim, cache):
        """Before the first step: the IMLS corner data need L_p (seed eq. 141), taken as the
        gradient of the lumped projection of the initial particle velocities."""
        if self.imls is not None:
            g = sim.assembly.assemble(sim.particles, cache, mode=transfer.MASS_MOMENTUM)
            with sim.particles.access("Lp") as Lp:
                transfer.velocity_gradient(cache.idx, cache.gw, self._ghost_velocity(g, sim),
                                           0, Lp)
        self.started = True

    def grid_update(self, sim, g, dt, out):
        return grid_update_euler(g, sim.assembly.o_fext, self.mask, self.vbc, self.resid, dt,
                                 sim.mass_tol, self.damping, self.local_damping, out)

    def contact(self, sim, g, dt, out):
        """The couplings' correction of v^{n+1} and a = (v^{n+1} - v^n)/dt."""
        for c in sim.couplings:
            c.apply(g, out, sim.dim, sim.mass_tol, 1.0 / dt, -1, 0.0, self.mask)

    def particle_update(self, sim, cache, loc, dt):
        parts = sim.particles
        if self.update == "xpic":
            self._xpic(sim, cache, loc, dt)
            return
        L = self.L.get(parts.local_size) if self._fused_l else self._no_l
        with parts.access("x", "v") as (x, v):
            if self.update == "apic":
                self._apic_affine(sim, cache, loc, x)
            transfer.g2p_blend(cache.idx, cache.w, cache.gw, loc, dt, self.flip, x, v, L)

    def _apic_affine(self, sim, cache, loc, x):
        """B_p from the new grid velocity at the old positions (before x is moved)."""
        g = sim.grid
        with sim.particles.access("B") as B:
            transfer.apic_b(cache.idx, cache.w, loc, x, g.local_nodes, B)

    def _xpic(self, sim, cache, loc, dt):
        """XPIC(m): V* = sum_{k=1..m} (-1)^{k+1} C(m,k) A^{k-1} v^L with A = M^-1 S M_p S^T."""
        parts, dim, m = sim.particles, sim.dim, self.xpic_order
        n = parts.local_size
        nown = self.mask.shape[0]
        vL = self.out_glob.getArray(readonly=True).reshape(-1, 3 * dim)[:, 2 * dim:]
        vstar_grid = m * vL
        term_loc = loc[:, 2 * dim:3 * dim]
        tmp = self.tmp.get(n)
        for k in range(2, m + 1):
            transfer.interpolate(cache.idx, cache.w, np.ascontiguousarray(term_loc), 0, tmp)
            g = sim.assembly.assemble(parts, cache, mode=transfer.MASS_MOMENTUM, velocity=tmp)
            term_loc = self._ghost_velocity(g, sim)
            term = self.vel_glob.getArray(readonly=True).reshape(nown, dim)
            vstar_grid = vstar_grid + (-1) ** (k + 1) * math.comb(m, k) * term
        self.vel_glob.getArray().reshape(nown, dim)[:] = vstar_grid
        self.dm_vel.globalToLocal(self.vel_glob, self.vel_loc)
        vstar = self.tmp.get(n)
        transfer.interpolate(cache.idx, cache.w,
                             self.vel_loc.getArray(readonly=True).reshape(-1, dim), 0, vstar)
        with parts.access("x", "v") as (x, v):
            xpic_particle_update(cache.idx, cache.w, loc, vstar, dt, x, v)

    # ----------------------------------------------------------- checkpoint
    def checkpoint_state(self):
        """What the next step depends on beyond the particle fields (checkpoints)."""
        state = {"stepper": self.name, "vmax": self.vmax, "external_work": self.external_work,
                 "started": int(self.started),
                 "dilation": self.dilation or 0.0}  # 0: not known yet
        for c in self.couplings_list:
            state.update(c.state())
        return state

    def restore_checkpoint_state(self, states, rank, same_layout):
        """The state of the same stepper (restart), or only the external work (a stage
        that changes the stepper starts it afresh)."""
        from petscmpm.io.checkpoint import rank_share

        self.external_work = rank_share(states, "external_work", rank, same_layout)
        for c in self.couplings_list:
            c.restore_state(states, rank, same_layout)
        if states[0].get("stepper") == self.name:
            self.vmax = float(states[0]["vmax"])
            self.started = bool(states[0]["started"])
            j = float(states[0].get("dilation", 0.0))  # 0 (not known, older files): from F
            self.dilation = j if j > 0 else None

    # --------------------------------------------------------------- checks
    def _check(self, sim, dt, step, time, bad, vmax, imax, bad_stress):
        """Collective blow-up and CFL checks; the error names step, time and particle id."""
        mpi = sim.mpi
        for what, local in (("velocity", bad), ("stress (J <= 0?)", bad_stress)):
            bad_id = sim.particles.flagged_id(local)
            if bad_id >= 0:
                raise BlowUpError(f"blow-up: particle id {bad_id} has a non-finite {what} "
                                  f"at step {step}, t = {time + dt:.6g} s")
        with sim.particles.access("id") as ids:
            fast_id = int(ids[imax, 0]) if ids.shape[0] else -1
        jlocal = step_dilation(sim) if self.cfl_density == "current" else sim.assembly.jmax
        every = mpi.allgather((vmax, fast_id, jlocal))
        vmax_all, fast = max(r[:2] for r in every)
        self.vmax = vmax_all
        self.dilation = max(1.0, max(r[2] for r in every))
        courant = dt * (self.wave_speed(sim) + vmax_all) / sim.grid.h
        limit = 0.5 * self.stability_limit()
        if courant > limit and not self.forced():
            raise BlowUpError(f"CFL violated: dt (c + |v|)/h = {courant:.3g} > {limit:.4g} at "
                              f"step {step}, t = {time + dt:.6g} s; fastest particle id {fast} "
                              f"(|v| = {vmax_all:.4g} m/s); reduce "
                              + ("-mpm_dt" if self.fixed_dt > 0 else "-mpm_cfl"))

    def forced(self):
        return False


class GenAlphaStepper(ExplicitStepper):
    """Explicit generalized-alpha (Hulbert & Chung 1996; seed eq. 83-96)."""

    name = "genalpha"
    genalpha = True
    p2g_vectors = ("v", "a")

    def __init__(self, reader, sim):
        reader.declare(*OPTIONS)
        self.params = genalpha_parameters(reader.get("mpm_genalpha_rho_b"))
        self.force = reader.get("mpm_genalpha_force")
        self.strain_from = reader.get("mpm_genalpha_strain")
        super().__init__(reader, sim)
        if self.strain_from == "velocity":
            self.strain_col = 0
        if self.fixed_dt > 0:
            limit = self.params.omega_stable * sim.grid.h / (2.0 * sim.material.wave_speed())
            if self.fixed_dt > limit and not self.force:
                raise UserError(
                    f"option -mpm_dt: value {self.fixed_dt!r} is not allowed; it exceeds the "
                    f"generalized-alpha stability limit Omega_s h/(2c) = {limit:.6g} s "
                    f"(rho_b = {self.params.rho_b:g}, Omega_s = {self.params.omega_stable:.4f}); "
                    "add -mpm_genalpha_force to run anyway")

    def _read_update(self, reader):
        self.update = "genalpha"

    def fields(self):
        return [("a", self.grid.dim, REAL), *super().fields()]

    def describe(self):
        p = self.params
        return {**super().describe(), "strain_increment": self.strain_from, "rho_b": p.rho_b,
                "alpha_m": p.alpha_m, "beta": p.beta, "gamma": p.gamma, "omega_s": p.omega_s,
                "omega_stable": p.omega_stable}

    def stability_limit(self):
        return self.params.omega_stable

    def forced(self):
        return self.force

    def start(self, sim, cache):
        """a_p^0 = S (M^-1 R(0)): particle accelerations consistent with the initial forces."""
        parts, dim = sim.particles, sim.dim
        g = sim.assembly.assemble(parts, cache)
        sim.assembly.residual(g, None, self.resid)
        with np.errstate(divide="ignore", invalid="ignore"):
            a0 = np.where(g[:, :1] > sim.mass_tol, self.resid / g[:, :1], 0.0) * self.mask
        self.vel_glob.getArray().reshape(-1, dim)[:] = a0
        self.dm_vel.globalToLocal(self.vel_glob, self.vel_loc)
        with parts.access("a") as a:
            transfer.interpolate(cache.idx, cache.w,
                                 self.vel_loc.getArray(readonly=True).reshape(-1, dim), 0, a)
        self.started = True

    def grid_update(self, sim, g, dt, out):
        p = self.params
        return grid_update_genalpha(g, sim.assembly.o_fext, self.mask, self.vbc, self.resid, dt,
                                    sim.mass_tol, self.damping, self.local_damping, p.alpha_m,
                                    p.beta, p.gamma, out)

    def contact(self, sim, g, dt, out):
        """The couplings' correction dv of v^{n+1}: a^{n+1} by dv/(gamma dt) (from v^{n+1} =
        v^n + dt((1-gamma) a^n + gamma a^{n+1})) and the Newmark displacement rate by
        dt beta dv/(gamma dt)."""
        p = self.params
        for c in sim.couplings:
            c.apply(g, out, sim.dim, sim.mass_tol, 1.0 / (p.gamma * dt), 4 * sim.dim,
                    p.beta / p.gamma, self.mask)

    def particle_update(self, sim, cache, loc, dt):
        p = self.params
        with sim.particles.access("x", "v", "a") as (x, v, a):
            g2p_genalpha(cache.idx, cache.w, loc, dt, p.beta, p.gamma, x, v, a)

