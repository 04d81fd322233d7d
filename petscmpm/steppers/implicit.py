"""Implicit Newton-Krylov stepper (PETSc SNES) on the shared residual assembly.

Unknowns: nodal displacement increments Δu on the DMDA.  For a trial Δu the particles get
H_p = Σ_i Δu_i ⊗ ∇w_ip, a trial F and stress from the material (nothing is committed), and
the shared P2G assembles f_int with the relative first Piola-Kirchhoff stress P_Δ
(petscmpm/materials/implicit_kernels.py).  The residual handed to SNES is
    F_i(Δu) = -(f^ext_i + f^int_i - m_i a_i(Δu))    on active, unconstrained dofs,
    F_i(Δu) = Δu_i                                 on constrained or massless dofs,
with a = 0 (quasi-static) or the Newmark acceleration
    a^{n+1} = (Δu - dt v^n - dt^2 (1/2 - β) a^n) / (β dt^2).
Implicit generalized-alpha (Chung & Hulbert 1993) evaluates the forces at the intermediate
configuration Δu_{1-α_f} = (1 - α_f) Δu and the inertia with (1 - α_m) a^{n+1} + α_m a^n:
    α_m = (2ρ∞ - 1)/(ρ∞ + 1),  α_f = ρ∞/(ρ∞ + 1),  γ = 1/2 - α_m + α_f,
    β = (1 - α_m + α_f)^2 / 4.
The Jacobian is assembled (CSR triplets from a numba kernel) as the consistent tangent
K = Σ_p V_p^n ∇w_ip A_Δ ∇w_jp (+ M / (β dt^2)), with constrained rows and columns replaced
by the identity, so it stays symmetric (for a symmetric A_Δ; ``-mpm_antilocking cell`` adds
the B-bar cell term of petscmpm/antilocking.py, which is not); -snes_mf /
-snes_mf_operator and every KSP/PC come from the options database.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from petsc4py import PETSc

from petscmpm import transfer
from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.particles import REAL
from petscmpm.steppers import solver_options
from petscmpm.steppers.frames import FRAMES, make_frame

OPTIONS = (
    Option("mpm_implicit_mode", "choice", "quasistatic", "implicit formulation: static "
           "equilibrium, Newmark, or the generalized-alpha of Chung & Hulbert (1993)",
           choices=("quasistatic", "newmark", "genalpha")),
    Option("mpm_implicit_rho_inf", "real", 0.8, "implicit generalized-alpha: spectral radius "
           "at infinite frequency", minimum=0.0, maximum=1.0),
    Option("mpm_load_steps", "int", 1, "quasi-static load steps (gravity and body forces "
           "ramped linearly over them from an unstressed start; applied at once on an "
           "initial stress or a previous stage's state)", minimum=1),
    Option("mpm_max_cuts", "int", 4, "times a non-converged step is retried with half the "
           "increment", minimum=0),
    Option("mpm_newmark_beta", "real", 0.25, "Newmark beta", minimum=0.0, strict_min=True,
           maximum=0.5),
    Option("mpm_newmark_gamma", "real", 0.5, "Newmark gamma", minimum=0.5, maximum=1.0),
    Option("mpm_implicit_frame", "choice", "updated", "implicit kinematics: updated "
           "Lagrangian (shapes at the current positions) or total Lagrangian (shapes at the "
           "reference positions; quasi-static, no loss of accuracy over load steps)",
           choices=FRAMES),
)


@nb.njit(cache=True)
def tangent_triplets(idx, gw, vol0, F, T, dim, rows, cols, vals):
    """Triplets (ghosted-local dof indices) of Σ_p V_p^n (∇w_i)_A T_aAbB (∇w_j)_B.

    A particle's stencil slots on the same node (CPDI's corners share nodes: 16 slots on 9
    nodes in 2D, 64 on 27 in 3D) are merged first, their gradients summed (the form is
    bilinear in them: the same matrix to round-off, (nn/unique)^2 fewer triplets), and the
    contraction is split, G_k,abB = Σ_A (∇w_k)_A T_aAbB once a node, then Σ_B G_k,abB
    (∇w_m)_B a node pair (dim^4 + dim^3 operations instead of dim^4 a pair).
    Slots without a gradient (a shape that touches fewer nodes than its stencil pads them,
    possibly with a far node index) add nothing and are skipped: their explicit zeros
    would couple nodes outside the DMDA's preallocated stencil, and every such entry costs
    PETSc a reallocation of the matrix (minutes at 1e5 particles)."""
    n, nn = idx.shape
    d2 = dim * dim
    node = np.empty(nn, dtype=np.int64)
    grad = np.empty((nn, dim))
    G = np.empty((nn, d2 * dim))
    q = 0
    for p in range(n):
        vol = vol0[p, 0] * transfer.det(F[p], dim)
        u = 0  # the particle's distinct nodes with a gradient
        for k in range(nn):
            if transfer.no_gradient(gw, p, k, dim):
                continue
            j = 0
            while j < u and node[j] != idx[p, k]:
                j += 1
            if j == u:
                node[u] = idx[p, k]
                for A in range(dim):
                    grad[u, A] = gw[p, k, A]
                u += 1
            else:
                for A in range(dim):
                    grad[j, A] += gw[p, k, A]
        for k in range(u):
            for a in range(dim):
                for b in range(dim):
                    for B in range(dim):
                        s = 0.0
                        for A in range(dim):
                            s += grad[k, A] * T[p, ((a * dim + A) * dim + b) * dim + B]
                        G[k, (a * dim + b) * dim + B] = s
        for k in range(u):
            for a in range(dim):
                r = node[k] * dim + a
                for m in range(u):
                    for b in range(dim):
                        s = 0.0
                        for B in range(dim):
                            s += G[k, (a * dim + b) * dim + B] * grad[m, B]
                        rows[q] = r
                        cols[q] = node[m] * dim + b
                        vals[q] = vol * s
                        q += 1
    return q


@nb.njit(cache=True)
def csr_from_triplets(rows, cols, vals, nrows):
    """Counting sort of (row, col, value) triplets into CSR with the duplicates of a row
    summed (a particle's corners share nodes, neighbours share rows: PETSc would otherwise
    search its rows once per triplet)."""
    count = np.zeros(nrows + 1, dtype=rows.dtype)
    for r in rows:
        count[r + 1] += 1
    for i in range(nrows):
        count[i + 1] += count[i]
    fill = count[:-1].copy()
    order = np.empty(rows.shape[0], dtype=np.int64)
    for q in range(rows.shape[0]):
        order[fill[rows[q]]] = q
        fill[rows[q]] += 1
    ncols = 0
    for q in range(cols.shape[0]):
        ncols = max(ncols, cols[q] + 1)
    where = np.full(ncols, -1, dtype=np.int64)
    indptr = np.zeros(nrows + 1, dtype=rows.dtype)
    c = np.empty_like(cols)
    v = np.empty_like(vals)
    k = 0
    for r in range(nrows):
        start = k
        for t in range(count[r], count[r + 1]):
            q = order[t]
            j = cols[q]
            if where[j] < start:  # first time in this row
                where[j] = k
                c[k] = j
                v[k] = vals[q]
                k += 1
            else:
                v[where[j]] += vals[q]
        indptr[r + 1] = k
    return indptr, c[:k], v[:k]


@nb.njit(cache=True)
def assemble_residual(g, o_fint, dim, mass, free, du, x, du_bc, a_coef, a_off, out):
    """out = -(f_ext + f_int - m a) on free dofs, the unknown minus its prescribed value
    elsewhere (identity rows); a = a_coef Δu + a_off, with Δu the masked unknown."""
    for i in range(g.shape[0]):
        for c in range(dim):
            if free[i, c] > 0.0:
                r = g[i, o_fint + c] + g[i, o_fint + dim + c]
                if a_coef != 0.0:
                    r -= mass[i] * (a_coef * du[i, c] + a_off[i, c])
                out[i, c] = -r
            else:
                out[i, c] = x[i, c] - du_bc[i, c]


class ImplicitStepper:
    name = "implicit"
    dims = (1, 2, 3)  # -mpm_dim values (petscmpm.dimensions; the total frame is plane)
    uses_solver = True
    genalpha = False

    def __init__(self, reader, sim):
        reader.declare(*OPTIONS)
        self.sim = sim
        if not hasattr(sim.material, "trial"):
            raise UserError(f"option -mpm_stepper: value 'implicit' is not allowed with "
                            f"-mpm_material {sim.material.name} (no consistent tangent); "
                            "use explicit or genalpha")
        why = getattr(sim.material, "implicit_error", lambda: None)()
        if why:
            raise UserError(why)
        grid = sim.grid
        self.dim = dim = grid.dim
        self.mode = reader.get("mpm_implicit_mode")
        self.max_cuts = reader.get("mpm_max_cuts")
        from petscmpm.steppers.explicit import OPTIONS as EXPLICIT

        reader.declare(*EXPLICIT)
        # quasi-static steps come from -mpm_load_steps: -mpm_dt stays unread (an error)
        self.fixed_dt = reader.get("mpm_dt") if self.mode != "quasistatic" else 0.0
        self.alpha_m = self.alpha_f = 0.0
        if self.mode == "quasistatic":
            self.load_steps = reader.get("mpm_load_steps")
        elif self.mode == "newmark":
            self.beta = reader.get("mpm_newmark_beta")
            self.gamma = reader.get("mpm_newmark_gamma")
        else:  # Chung & Hulbert (1993), eq. 25-27 of their paper
            r = reader.get("mpm_implicit_rho_inf")
            self.alpha_m = (2 * r - 1) / (r + 1)
            self.alpha_f = r / (r + 1)
            self.gamma = 0.5 - self.alpha_m + self.alpha_f
            self.beta = 0.25 * (1 - self.alpha_m + self.alpha_f) ** 2
        if self.mode != "quasistatic":
            if self.fixed_dt <= 0:
                raise UserError("option -mpm_dt: value 0 is not allowed; the implicit "
                                "dynamic stepper needs a fixed time step")
        self.dynamic = self.mode != "quasistatic"
        self.antilocking = None
        kind = reader.get("mpm_antilocking")
        if kind == "node":
            raise UserError("option -mpm_antilocking: value 'node' is not allowed with "
                            "-mpm_stepper implicit; allowed: none|cell")
        if kind == "cell":
            from petscmpm.antilocking import ImplicitAntiLocking

            self.antilocking = ImplicitAntiLocking(grid)
        self.frame = make_frame(reader.get("mpm_implicit_frame"), dim)
        if self.frame.name == "total":
            if self.dynamic:
                raise UserError(f"option -mpm_implicit_frame: value 'total' is not allowed "
                                f"with -mpm_implicit_mode {self.mode}; use quasistatic")
            if hasattr(sim.shape, "advect"):
                raise UserError(f"option -mpm_implicit_frame: value 'total' is not allowed "
                                f"with -mpm_shape {sim.shape_name} (its corners move with the "
                                "grid); use cpdi1, cpgimp, ugimp, linear or a B-spline")
        self.p2g_vectors = ("v", "a") if self.dynamic else ("v",)
        self.force_scale = 1.0  # 1 - alpha_f while solving, 1 when committing
        da = grid.da
        self.da = da
        self.x = da.createGlobalVec()
        self.r = da.createGlobalVec()
        self.du_loc = da.createLocalVec()
        self._work = da.createGlobalVec()
        self.J = da.createMat()
        self.J.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        # the rigid-body modes of the nodal displacements (3 in 2D, 6 in 3D, from the grid's
        # coordinates): the near-null space of elasticity that GAMG builds its coarse spaces
        # from (PETSc manual, PCGAMG): Krylov iterations 205 -> 166 on the 2D column, 348 ->
        # 256 on the 3D cut, the same answers to 1e-13 (docs/performance.md, session 19)
        self.J.setNearNullSpace(PETSc.NullSpace().createRigidBody(da.getCoordinates()))
        self.snes = PETSc.SNES().create(comm=grid.comm)
        self.snes.setFunction(self._function, self.r)
        self.snes.setJacobian(self._jacobian, self.J, self.J)
        self.snes.setConvergenceHistory(length=200, reset=True)
        solver_options.set_from_options(self.snes)
        self._solver_checked = False
        nown = int(np.prod(grid.owned_shape))
        self.bc = grid.bc_mask.reshape(nown, dim)
        self.vbc = grid.bc_velocity.reshape(nown, dim)
        self.state = {}
        self.external_work = 0.0
        self.vmax = 0.0
        self.newton_total = 0
        self.krylov_total = 0
        self.history = []  # per step: (newton its, krylov its, residual norms)

    # ------------------------------------------------------------ plugin API
    def fields(self):
        out = [("a", self.dim, REAL)] if self.dynamic else []
        return out + [(n, bs, REAL) for n, bs, _ in self.frame.fields]

    def affine_field(self):
        return None

    def affine_kind(self, shape):
        return transfer.AFFINE_GIVEN

    def describe(self):
        d = {"stepper": "implicit", "mode": self.mode, "newton_iterations": self.newton_total,
             "krylov_iterations": self.krylov_total, "snes_type": self.snes.getType(),
             "ksp_type": self.snes.getKSP().getType(),
             "pc_type": self.snes.getKSP().getPC().getType()}
        if self.dynamic:
            d.update(beta=self.beta, gamma=self.gamma, alpha_m=self.alpha_m,
                     alpha_f=self.alpha_f)
        return d

    def next_dt(self, sim, remaining):
        if self.mode == "quasistatic":
            dt = sim.final_time / self.load_steps
        else:
            dt = self.fixed_dt
        if dt >= remaining * (1 - 1e-12):
            return remaining
        return remaining / int(np.ceil(remaining / dt - 1e-9))

    def _volume_F(self):
        """The F that sets the P2G volumes: the particles' own, or I in the total frame."""
        if self.frame.name == "updated":
            return None
        return self.frame.identity(self.sim.particles.local_size)

    # ----------------------------------------------------------- checkpoint
    def checkpoint_state(self):
        return {"stepper": self.name, "external_work": self.external_work,
                "newton_total": self.newton_total, "krylov_total": self.krylov_total}

    def restore_checkpoint_state(self, states, rank, same_layout):
        from petscmpm.io.checkpoint import rank_share

        self.external_work = rank_share(states, "external_work", rank, same_layout)
        if states[0].get("stepper") == self.name:
            self.newton_total = int(states[0]["newton_total"])
            self.krylov_total = int(states[0]["krylov_total"])

    # --------------------------------------------------------------- kernels
    def _gradients(self, X):
        """Δu (owned, masked) -> ghosted local -> H_p at every particle."""
        sim = self.sim
        xa = X.getArray(readonly=True).reshape(-1, self.dim)
        self._du_owned = xa * self.free + self.du_bc
        work = self._work
        work.getArray().reshape(-1, self.dim)[:] = self.force_scale * self._du_owned
        self.da.globalToLocal(work, self.du_loc)
        loc = self.du_loc.getArray(readonly=True).reshape(-1, self.dim)
        n = sim.particles.local_size
        if self._H.shape[0] != n:
            self._H = np.zeros((n, self.dim * self.dim))
        transfer.velocity_gradient(sim.cache.idx, sim.cache.gw, loc, 0, self._H)
        return self._H

    def _trial(self, X):
        sim = self.sim
        H = self._gradients(X)
        if self.antilocking is not None:  # B-bar: the cell-mean volumetric part
            self.antilocking.smooth(sim, H)
        n = H.shape[0]
        st = self.state
        if st.get("n") != n:
            st.update(n=n, F=np.zeros((n, self.dim**2)), stress=np.zeros((n, self.dim**2)),
                      P=np.zeros((n, self.dim**2)))
        H = self.frame.current_gradient(sim.particles, H)
        sim.material.trial(sim.particles, H, st)
        self.frame.stress_for_p2g(sim.material, H, st)
        return H

    def _function(self, snes, X, Fv):
        sim = self.sim
        self._trial(X)
        g = sim.assembly.assemble(sim.particles, sim.cache, stress=self.state["P"],
                                  mode=transfer.FORCES, F=self._volume_F())
        out = Fv.getArray().reshape(-1, self.dim)
        o = sim.assembly.o_fint  # f_int + f_ext at this iterate (reactions after the solve)
        self.node_forces = g[:, o:o + self.dim] + g[:, o + self.dim:o + 2 * self.dim]
        assemble_residual(g, sim.assembly.o_fint, self.dim, self.mass, self.free,
                          self._du_owned, X.getArray(readonly=True).reshape(-1, self.dim),
                          self.du_bc, self.a_coef, self.a_off, out)

    def _jacobian(self, snes, X, J, P):
        if P.getType() == PETSc.Mat.Type.MFFD:  # -snes_mf: nothing to assemble
            P.assemble()
            if J != P:
                J.assemble()
            return
        sim = self.sim
        H = self._trial(X)
        n, dim = H.shape[0], self.dim
        T = np.zeros((n, dim**4))
        sim.material.tangent(self.frame.view(sim.particles), H, self.state, T)
        self.frame.reference_tangent(sim.material, sim.particles, T)
        nn = sim.cache.idx.shape[1]
        m = n * (nn * dim) ** 2
        nown = self.mass.shape[0]
        al = self.antilocking
        view = self.frame.view(sim.particles)
        if al is not None:
            from petscmpm.antilocking import cell_tangent_triplets, project_tangent

            T0 = T.copy()
            project_tangent(T, dim)
            with view.access("vol0", "F") as (v0, F), sim.particles.access("mass") as ms:
                cargs = (al.order, al.starts, sim.cache.idx, sim.cache.gw, v0, F, T0, ms, dim)
                empty = np.zeros(0, dtype=PETSc.IntType)
                m += cell_tangent_triplets(*cargs, empty, empty, np.zeros(0), 0, True)
        rows = np.empty(m + nown * dim, dtype=PETSc.IntType)
        cols = np.empty_like(rows)
        vals = np.zeros(m + nown * dim)
        with view.access("vol0", "F") as (v0, F):
            q = tangent_triplets(sim.cache.idx, sim.cache.gw, v0, F, T, dim, rows, cols, vals)
        if al is not None:
            with view.access("vol0", "F") as (v0, F), sim.particles.access("mass") as ms:
                q = cell_tangent_triplets(al.order, al.starts, sim.cache.idx, sim.cache.gw, v0,
                                          F, T0, ms, dim, rows, cols, vals, q, False)
        vals[:q] *= self.force_scale  # d H_{1-alpha_f} / d du
        # inertia and the identity on every owned dof (value set below) keep the diagonal
        own = self._owned_local_dofs
        rows[q:q + own.size] = own
        cols[q:q + own.size] = own
        vals[q:q + own.size] = (self.a_coef * np.repeat(self.mass, dim)).reshape(-1)
        total = q + own.size
        # CSR over ghosted-local rows into the DMDA-preallocated matrix (its stencil covers
        # every particle-coupled node pair; duplicates are added)
        indptr, c, v = csr_from_triplets(rows[:total], cols[:total], vals[:total],
                                         self.du_loc.getLocalSize())
        P.zeroEntries()
        P.setValuesLocalCSR(indptr, c, v, addv=PETSc.InsertMode.ADD_VALUES)
        P.assemble()
        P.zeroRowsColumns(self._constrained_global, diag=1.0)
        if J != P:
            J.assemble()

    # ------------------------------------------------------------------ step
    def _prepare(self, sim, dt):
        """Mass, grid velocity/acceleration and the free-dof mask for this step."""
        grid, dim = sim.grid, self.dim
        cache = sim.cache
        cache.resize(sim.particles.local_size)
        sim.particles.position_field = self.frame.position_field
        ref = self.frame.view(sim.particles)
        with ref.access("x") as x:
            sim.shape.evaluate(grid, x, cache, ref)
            if self.antilocking is not None:
                self.antilocking.locate(sim, x)
        if sim.filter is not None:  # project the committed state before the solve
            sim.filter.apply(sim, cache)
        self._H = np.zeros((0, dim * dim))
        self.state = {}
        g = sim.assembly.assemble(sim.particles, cache, mode=transfer.MASS_MOMENTUM)
        self.mass = g[:, 0].copy()
        active = (self.mass > sim.mass_tol)[:, None]
        self.free = (self.bc * active).astype(float)
        # prescribed displacement increments of region BCs (velocity x dt), active nodes only
        self.du_bc = self.vbc * dt * (1.0 - self.bc) * active
        with np.errstate(divide="ignore", invalid="ignore"):
            self.v_n = np.where(active, g[:, 1:1 + dim] / self.mass[:, None], 0.0) * self.free
            self.a_n = (np.where(active, g[:, 1 + dim:1 + 2 * dim] / self.mass[:, None], 0.0)
                        * self.free if self.dynamic else np.zeros_like(self.v_n))
        if self.dynamic:
            b = self.beta
            # Newmark: a^{n+1} = c du + o;  inertia at 1 - alpha_m: (1-am) a^{n+1} + am a^n
            self.newmark_coef = 1.0 / (b * dt * dt)
            self.newmark_off = -(dt * self.v_n + dt * dt * (0.5 - b) * self.a_n) / (b * dt * dt)
            am = self.alpha_m
            self.a_coef = (1 - am) * self.newmark_coef
            self.a_off = (1 - am) * self.newmark_off + am * self.a_n
            self.force_scale = 1.0 - self.alpha_f
        else:
            self.a_coef = 0.0
            self.a_off = np.zeros_like(self.v_n)
        start = self.x.getOwnershipRange()[0]
        flat = self.free.reshape(-1)
        self._constrained_global = (start + np.flatnonzero(flat == 0)).astype(PETSc.IntType)
        # ghosted-local index of each owned dof (x fastest within the ghosted box)
        nodes = grid.owned_local_nodes()
        self._owned_local_dofs = (nodes[:, None] * dim + np.arange(dim)).reshape(-1).astype(
            PETSc.IntType)

    def step(self, sim, dt, step, time):
        """One load/time step; a failed solve is retried with half the increment."""
        if getattr(self, "_gravity0", None) is None:
            self._gravity0 = sim.assembly.gravity.copy()
        t_done, t_target, inc, cuts = time, time + dt, dt, 0
        while t_done < t_target - 1e-12 * dt:
            sub = min(inc, t_target - t_done)
            t_new = t_done + sub
            if self.mode == "quasistatic" and sim.run_state.get("load_ramp", 1):
                # load factor = pseudo-time / final time (from an unstressed start)
                sim.assembly.gravity = self._gravity0 * min(1.0, t_new / sim.final_time)
            sim.case.body_force(sim, t_new - self.alpha_f * sub)
            with sim.timers("Shape"):
                self._prepare(sim, sub)
            self.x.getArray()[:] = self.du_bc.reshape(-1)
            with sim.timers("Grid update"):
                reason, its, lits, norms = solver_options.solve(self.snes, self.x,
                                                                self._solver_checked)
            self._solver_checked = True
            self.newton_total += its
            self.krylov_total += lits
            if reason > 0:
                self.history.append({"step": step, "t": t_new, "newton": its, "krylov": lits,
                                     "cuts": cuts, "residuals": norms})
                with sim.timers("G2P"):
                    self._commit(sim, sub)
                t_done = t_new
                if t_done < t_target - 1e-12 * dt:  # more sub-steps: particles must be home
                    sim.particles.handle_outside(sim.grid, sim.outside, step, t_done)
                    sim.particles.migrate(sim.grid)
                continue
            if self.dynamic or cuts >= self.max_cuts:
                raise UserError(
                    f"implicit step {step} (t = {t_done:.6g} s -> {t_new:.6g} s) did not "
                    f"converge: SNES reason {reason} after {its} Newton iterations and "
                    f"{cuts} cuts of the increment (-mpm_max_cuts {self.max_cuts}); see "
                    "-snes_monitor -ksp_converged_reason" +
                    ("; reduce -mpm_dt" if self.dynamic else ""))
            cuts += 1
            inc = 0.5 * sub

    def _commit(self, sim, dt):
        """Accept the converged increment: F, stress, positions, velocities, accelerations."""
        dim = self.dim
        scale, self.force_scale = self.force_scale, 1.0
        self._trial(self.x)  # the full increment, not the alpha_f point
        self.force_scale = scale
        sim.material.commit(sim.particles, self.state)
        du = self._du_owned
        if self.dynamic:
            a_new = (self.newmark_coef * du + self.newmark_off) * self.free
            v_new = (self.v_n + dt * ((1 - self.gamma) * self.a_n + self.gamma * a_new)) * self.free
            grid_vals = np.concatenate([du, v_new - self.v_n, a_new], axis=1)
        else:
            grid_vals = np.concatenate([du, np.zeros_like(du), np.zeros_like(du)], axis=1)
        dm = sim.grid.dm_with_dof(3 * dim)
        gv, lv = dm.createGlobalVec(), dm.createLocalVec()
        gv.getArray().reshape(-1, 3 * dim)[:] = grid_vals
        dm.globalToLocal(gv, lv)
        loc = lv.getArray(readonly=True).reshape(-1, 3 * dim)
        n = sim.particles.local_size
        tmp = np.zeros((n, dim))
        if hasattr(sim.shape, "advect"):  # CPDI2 corners move by the grid displacement
            sim.shape.advect(sim, loc, 0, 1.0)
        with sim.particles.access("x", "v") as (x, v):
            transfer.interpolate(sim.cache.idx, sim.cache.w, loc, 0, tmp)
            x += tmp
            if self.dynamic:
                transfer.interpolate(sim.cache.idx, sim.cache.w, loc, dim, tmp)
                v += tmp
        if self.dynamic:
            with sim.particles.access("a") as a:
                transfer.interpolate(sim.cache.idx, sim.cache.w, loc, 2 * dim, a)
