"""P2G conservation on 2 ranks and shape-function identities (linear, uGIMP)."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, read_opts_file
from petsc4py import PETSc

BOX = {"mpm_case": "mms_vibration", "mms_amplitude": 0.0, "mpm_final_time": 1e-3}


@pytest.mark.parametrize("dim,shape", [(1, "linear"), (1, "ugimp"), (2, "linear"), (2, "ugimp")])
def test_p2g_conserves_mass_momentum_and_internal_force_sum(dim, shape):
    # Claim: partition of unity (sum_i w_ip = 1) and sum_i grad w_ip = 0 make P2G conserve
    # total mass and momentum exactly and give zero net internal force; the only error is
    # round-off (tolerance 1e-13 relative, ~100 ulp over ~1e3 particles).  Particles are
    # jittered randomly, so they sit on both sides of the rank boundary and in cells whose
    # nodes are ghosts of the neighbour rank.
    sim = make_sim({**BOX, "mpm_dim": dim, "mpm_shape": shape, "mpm_h": 1 / 16, "mpm_ppc": 3})
    rng = np.random.default_rng(1 + COMM.rank)
    grid = sim.grid
    with sim.particles.access("x", "v", "stress", "mass") as (x, v, s, m):
        # stay inside this rank's cells (no migration needed) and away from the outer faces
        start, end = grid.owned_cells()
        lo = grid.lo + grid.h * start
        hi = grid.lo + grid.h * end
        x[:] = np.clip(x + rng.uniform(-0.3, 0.3, x.shape) * grid.h, lo + 1e-9, hi - 1e-9)
        x[:] = np.clip(x, grid.lo + grid.h, grid.hi - grid.h)
        v[:] = rng.normal(size=v.shape)
        s[:] = rng.normal(size=s.shape) * 1e3
        mass_p = np.array([m.sum(), *(m[:, 0:1] * v).sum(axis=0)])
    sim.particles.migrate(grid)
    sim.cache.resize(sim.particles.local_size)
    with sim.particles.access("x") as x:
        sim.shape.evaluate(grid, x, sim.cache, sim.particles)
    g = sim.assembly.assemble(sim.particles, sim.cache)
    grid_tot = np.concatenate([[g[:, 0].sum()], g[:, 1 : 1 + dim].sum(axis=0)])
    fint = g[:, 1 + dim : 1 + 2 * dim].sum(axis=0)
    mass_p = COMM.allreduce(mass_p)
    grid_tot = COMM.allreduce(grid_tot)
    fint = COMM.allreduce(fint)
    fscale = COMM.allreduce(np.abs(g[:, 1 + dim : 1 + 2 * dim]).sum())
    rel = np.abs(grid_tot - mass_p) / np.maximum(np.abs(mass_p), 1e-300)
    PETSc.Sys.Print(f"\n{dim}D {shape}: mass/momentum rel. errors {rel}, "
                    f"net f_int / sum|f_int| = {np.abs(fint).max() / fscale:.2e}")
    assert all_true(np.all(rel < 1e-13) and np.abs(fint).max() < 1e-13 * fscale)


@pytest.mark.parametrize("dim,shape", [(1, "linear"), (1, "ugimp"), (2, "linear"), (2, "ugimp"),
                                       (1, "bspline2"), (2, "bspline2"), (1, "bspline3"),
                                       (2, "bspline3")])
def test_shape_partition_of_unity_and_zero_gradient_sum(dim, shape):
    # Claim: sum_i w_ip = 1 and sum_i grad w_ip = 0 at random interior positions, to
    # round-off (1e-14 absolute; weights are O(1), gradients O(1/h) = O(16)).
    sim = make_sim({**BOX, "mpm_dim": dim, "mpm_shape": shape, "mpm_h": 1 / 16})
    grid = sim.grid
    rng = np.random.default_rng(7 + COMM.rank)
    start, end = grid.owned_cells()
    x = rng.uniform(grid.lo + grid.h * np.maximum(start, 1), grid.lo + grid.h *
                    np.minimum(end, np.array(grid.ncells) - 1), size=(500, dim))
    sim.cache.resize(500)
    sim.shape.evaluate(grid, x, sim.cache)
    pu = np.abs(sim.cache.w.sum(axis=1) - 1).max()
    gs = np.abs(sim.cache.gw.sum(axis=1)).max()
    assert all_true(pu < 1e-14 and gs < 1e-12), (pu, gs)


@pytest.mark.parametrize("dim", [1, 2])
def test_cpgimp_partition_of_unity_for_any_domain_width(dim):
    # Claim: the general hat-box convolution keeps sum_i w = 1 and sum_i grad w = 0 for
    # every half-width 0 < l < h (stretched and compressed domains), round-off only.
    sim = make_sim({**BOX, "mpm_dim": dim, "mpm_shape": "cpgimp", "mpm_h": 1 / 16})
    grid = sim.grid
    rng = np.random.default_rng(11 + COMM.rank)
    start, end = grid.owned_cells()
    x = rng.uniform(grid.lo + grid.h * np.maximum(start, 2), grid.lo + grid.h *
                    np.minimum(end, np.array(grid.ncells) - 2), size=(500, dim))
    lp = rng.uniform(0.02, 0.98, size=(500, dim))
    sim.cache.resize(500)
    type(sim.shape).evaluator(x, grid.lo, grid.h, np.asarray(grid.ncells, dtype=np.int64),
                              grid.ghost_start, grid.ghost_size, lp, sim.cache.idx,
                              sim.cache.w, sim.cache.gw)
    pu = np.abs(sim.cache.w.sum(axis=1) - 1).max()
    gs = np.abs(sim.cache.gw.sum(axis=1)).max()
    assert all_true(pu < 1e-14 and gs < 1e-12), (pu, gs)


def test_cpgimp_stretch_uses_the_right_stretch_tensor():
    # Claim: for F = R U with a rotation R, cpgimp_stretch's half-widths are l0 U_dd
    # (rotation-free), cpgimp's l0 F_dd; checked on F = R(30 deg) diag(1.2, 0.8).
    from petscmpm.shapes.cpgimp import _half_widths

    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    U = np.diag([1.2, 0.8])
    F = (np.array([[c, -s], [s, c]]) @ U).reshape(1, 4)
    out = np.zeros((1, 2))
    _half_widths(F, np.full((1, 2), 0.25), True, out)
    ok = np.allclose(out[0], 0.25 * np.diag(U), rtol=1e-14)
    _half_widths(F, np.full((1, 2), 0.25), False, out)
    ok &= np.allclose(out[0], 0.25 * np.array([F[0, 0], F[0, 3]]), rtol=1e-14)
    assert all_true(ok)


@pytest.mark.parametrize("dim", [1, 2])
def test_cpdi1_partition_of_unity_and_gradient_of_a_linear_field(dim):
    # Claim (Sadeghirad et al. 2011): for any parallelogram domain the corner weights sum to
    # one, the gradients to zero, and sum_i x_i (x) grad S_ip = I (a linear field's gradient
    # is exact), to round-off; F random with det F in (0.5, 1.5).
    from petscmpm.shapes.cpdi import cpdi1_evaluate

    sim = make_sim({**BOX, "mpm_dim": dim, "mpm_shape": "cpdi1", "mpm_h": 1 / 16})
    grid = sim.grid
    rng = np.random.default_rng(5 + COMM.rank)
    start, end = grid.owned_cells()
    n = 400
    x = rng.uniform(grid.lo + grid.h * np.maximum(start, 2), grid.lo + grid.h *
                    np.minimum(end, np.array(grid.ncells) - 2), size=(n, dim))
    F = np.eye(dim).reshape(1, -1) + rng.uniform(-0.3, 0.3, size=(n, dim * dim))
    sim.cache.resize(n)
    R0 = np.tile((grid.h / 4 * np.eye(dim)).reshape(1, -1), (n, 1))
    bad = cpdi1_evaluate(x, F, R0, grid.lo, grid.h, np.asarray(grid.ncells),
                         grid.ghost_start, grid.ghost_size, 2, sim.cache.idx, sim.cache.w,
                         sim.cache.gw)
    c = sim.cache
    gi = c.idx % grid.ghost_size[0] + grid.ghost_start[0]
    xs = [grid.lo[0] + grid.h * gi]
    if dim == 2:
        xs.append(grid.lo[1] + grid.h * (c.idx // grid.ghost_size[0] + grid.ghost_start[1]))
    ident = np.stack([np.einsum("pk,pkb->pb", xs[a], c.gw) for a in range(dim)], axis=1)
    err = np.abs(ident - np.eye(dim)[None]).max()
    pu = np.abs(c.w.sum(axis=1) - 1).max()
    gs = np.abs(c.gw.sum(axis=1)).max()
    assert all_true(bad == -1 and pu < 1e-14 and gs < 1e-11 and err < 1e-11), (pu, gs, err)


@pytest.mark.parametrize("dim,shape", [(1, "bspline2"), (1, "bspline3"), (2, "bspline2"),
                                       (2, "bspline3"), (1, "ddmp"), (2, "ddmp")])
def test_bspline_boundary_treatment_keeps_unity_and_linear_reproduction(dim, shape):
    # Claim: with the extrapolated boundary function (B-splines) and the boundary-aware
    # node-based integrals (DDMP), sum_i w = 1, sum_i grad w = 0 and
    # sum_i x_i (x) grad w = I hold in the cells next to the faces too (round-off).
    sim = make_sim({**BOX, "mpm_dim": dim, "mpm_shape": shape, "mpm_h": 1 / 16})
    grid = sim.grid
    rng = np.random.default_rng(3 + COMM.rank)
    start, end = grid.owned_cells()
    n = 400
    x = rng.uniform(grid.lo + grid.h * start, grid.lo + grid.h * end, size=(n, dim))
    x[: n // 2, 0] = rng.uniform(0, 1.5 * grid.h, n // 2)  # next to the xmin face
    x[: n // 2, 0] = np.where(rng.random(n // 2) < 0.5, x[: n // 2, 0], 1 - x[: n // 2, 0])
    mine = np.all((x >= grid.lo + grid.h * start) & (x < grid.lo + grid.h * end), axis=1)
    x = x[mine]
    sim.cache.resize(x.shape[0])
    sim.shape.evaluate(grid, x, sim.cache, sim.particles)
    c = sim.cache
    xs = [grid.lo[0] + grid.h * (c.idx % grid.ghost_size[0] + grid.ghost_start[0])]
    if dim == 2:
        xs.append(grid.lo[1] + grid.h * (c.idx // grid.ghost_size[0] + grid.ghost_start[1]))
    ident = np.stack([np.einsum("pk,pkb->pb", xs[a], c.gw) for a in range(dim)], axis=1)
    ok = (np.abs(c.w.sum(axis=1) - 1).max(initial=0) < 1e-14
          and np.abs(c.gw.sum(axis=1)).max(initial=0) < 1e-11
          and np.abs(ident - np.eye(dim)[None]).max(initial=0) < 1e-11)
    assert all_true(ok)


def test_cpdi2_weights_and_gradients_on_random_quadrilaterals():
    # Claim: for convex quadrilaterals (random corner perturbations of a square) the CPDI2
    # weights sum to one, gradients to zero and sum_i x_i (x) grad S = I, to round-off.
    from petscmpm.shapes.cpdi import cpdi2_evaluate

    sim = make_sim({**BOX, "mpm_dim": 2, "mpm_shape": "cpdi2", "mpm_h": 1 / 16})
    grid = sim.grid
    rng = np.random.default_rng(9 + COMM.rank)
    start, end = grid.owned_cells()
    n = 300
    x = rng.uniform(grid.lo + grid.h * np.maximum(start, 2), grid.lo + grid.h *
                    np.minimum(end, np.array(grid.ncells) - 2), size=(n, 2))
    l0 = grid.h / 4
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * l0
    corners = (x[:, None, :] + sq[None] + rng.uniform(-0.3, 0.3, (n, 4, 2)) * l0).reshape(n, 8)
    sim.cache.resize(n)
    bad = cpdi2_evaluate(x, corners, grid.lo, grid.h, np.asarray(grid.ncells),
                         grid.ghost_start, grid.ghost_size, 2, sim.cache.idx, sim.cache.w,
                         sim.cache.gw)
    c = sim.cache
    xs = [grid.lo[0] + grid.h * (c.idx % grid.ghost_size[0] + grid.ghost_start[0]),
          grid.lo[1] + grid.h * (c.idx // grid.ghost_size[0] + grid.ghost_start[1])]
    ident = np.stack([np.einsum("pk,pkb->pb", xs[a], c.gw) for a in range(2)], axis=1)
    ok = (bad == -1 and np.abs(c.w.sum(axis=1) - 1).max() < 1e-14
          and np.abs(c.gw.sum(axis=1)).max() < 1e-11
          and np.abs(ident - np.eye(2)[None]).max() < 1e-11)
    assert all_true(ok)


def test_ddmp_gradient_reaches_only_nodes_with_mass_at_a_free_surface():
    # Claim: DDMP's node-based gradient integrates over the occupied cells, so on the
    # ring (polar rims cutting cells) no particle puts gradient weight on a node without
    # mass (exactly 0 entries; the grid integrals of session 2 put up to 24 % of a rim
    # particle's gradient on such nodes, 257 of 1008 particles at h = 0.025).
    opts = read_opts_file("mms_ring.opts")
    opts.pop("mpm_monitor")
    sim = make_sim({**opts, "mpm_shape": "ddmp", "mpm_h": 0.025})
    with sim.particles.access("x") as x:
        sim.cache.resize(x.shape[0])
        sim.shape.evaluate(sim.grid, x, sim.cache, sim.particles)
    a = sim.assembly
    a.assemble(sim.particles, sim.cache)
    a.da.globalToLocal(a.glob, a.loc)  # the summed nodal masses, ghosts included
    mass = a.loc.getArray(readonly=True).reshape(-1, a.dof)[:, 0]
    g = np.abs(sim.cache.gw).sum(axis=2)
    stray = int(np.count_nonzero((mass[sim.cache.idx] <= 0.0) & (g > 0.0)))
    assert all_true(stray == 0), stray
