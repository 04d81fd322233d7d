"""Null-space filter (seed §4.2): noise removal, no-op without null space, affine fields,
force neutrality and rank independence."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, read_opts_file, run_case
from petsc4py import PETSc

from petscmpm import transfer

WAVE = read_opts_file("wave_1d.opts")
BOX = {"mpm_case": "mms_vibration", "mms_amplitude": 0.0, "mpm_final_time": 1e-3,
       "mpm_filter": "nullspace"}


def strain_of(sim):
    f = sim.gather_fields(["strain"])
    return COMM.bcast(f["strain"][:, 0] if f is not None else None)


@pytest.mark.parametrize("shape,factor", [("linear", 10.0), ("ugimp", 5.0), ("ddmp", 5.0)])
def test_filter_removes_the_wave_noise_at_two_points_per_cell(shape, factor):
    # Claim (issue 6): at 2 points per cell the RMS strain error where the pulse has left
    # (|x - L| < 0.2 m at t = 5 ms) is >= 10x smaller with the filter for linear MPM.
    # Measured: 1.35e-4 without, 6.4e-6 with (21x); what remains equals the 1-point-per-cell
    # noise (6.6e-6), the grid's own dispersion, so the margin is not a tuning artefact.
    # uGIMP and DDMP with the cell mapping: 9.3e-5 -> 6.6e-6 (14x) and 9.3e-5 -> 8.6e-6
    # (11x); asserted at 5x, as those ratios depend on how the domains overlap the nodes.
    # The pulse starts at x = 1 m, on the rank boundary of the 2-rank run.
    base = {**WAVE, "mpm_shape": shape}
    plain = run_case({**base, "mpm_filter": "none"}).summary["errors"]
    filt = run_case(base).summary["errors"]
    ratio = plain["strain_noise_rms"] / filt["strain_noise_rms"]
    PETSc.Sys.Print(f"\nwave noise ({shape}): FLIP {plain['strain_noise_rms']:.3e}, filtered "
                    f"{filt['strain_noise_rms']:.3e}, ratio {ratio:.1f}")
    assert all_true(ratio >= factor), ratio


def test_filter_is_a_round_off_no_op_at_one_point_per_cell():
    # Claim: with 1 point per cell the local mapping has full column rank, no null space,
    # so the filtered run equals the plain one to round-off (1e-12 relative on the strain
    # after 1000 steps; measured 4e-15).
    one = {**WAVE, "mpm_ppc": 1}
    a = strain_of(run_case({**one, "mpm_filter": "none"}))
    sim = run_case(one)
    b = strain_of(sim)
    rel = np.abs(a - b).max() / np.abs(a).max()
    assert all_true(rel < 1e-12 and sim.filter.cells_with_null == 0), rel


def _jittered(dim, shape, mapping="shape"):
    """A filtered simulation whose particles were moved randomly inside their rank's cells
    (next to the rank boundary too), with shapes evaluated at the new positions."""
    sim = make_sim({**BOX, "mpm_dim": dim, "mpm_shape": shape, "mpm_h": 1 / 8, "mpm_ppc": 3,
                    "mpm_filter_mapping": mapping})
    grid = sim.grid
    rng = np.random.default_rng(3 + COMM.rank)
    with sim.particles.access("x", "F") as (x, F):
        start, end = grid.owned_cells()
        lo, hi = grid.lo + grid.h * start, grid.lo + grid.h * end
        x[:] = np.clip(x + rng.uniform(-0.3, 0.3, x.shape) * grid.h, lo + 1e-9, hi - 1e-9)
        F[:] += 0.02 * rng.normal(size=F.shape)  # non-uniform volumes weight the projection
    sim.cache.resize(sim.particles.local_size)
    with sim.particles.access("x") as x:
        sim.shape.evaluate(grid, x, sim.cache, sim.particles)
    return sim, rng


def _ghost_nodes(grid):
    """Coordinates (nodes, dim) of this rank's ghosted local nodes, x fastest."""
    axes = [grid.lo[d] + grid.h * (grid.ghost_start[d] + np.arange(grid.ghost_size[d]))
            for d in range(grid.dim)]
    mesh = np.meshgrid(*axes[::-1], indexing="ij")[::-1]
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


CASES = [(d, s) for d in (1, 2) for s in ("linear", "ugimp", "ddmp")]


@pytest.mark.parametrize("mapping", ["shape", "cell"])
@pytest.mark.parametrize("dim,shape", CASES)
def test_filtered_velocity_gradient_keeps_affine_fields_and_grid_gradients(dim, shape, mapping):
    # Claims: (1) an affine velocity v = C x + b, whose gradient every shape reproduces,
    # passes the filter unchanged: filtered L = C to round-off (1e-12 relative), for both
    # mappings; (2) with the shape's own mapping, any grid velocity gradient L = G^T v lies
    # in the column space, so the filter leaves it unchanged too (the projection of eq. 111
    # is the identity on what the grid made).  (The cell mapping uses the multilinear
    # hats, so (2) holds there for linear shapes only.)
    sim, rng = _jittered(dim, shape, mapping)
    X = _ghost_nodes(sim.grid)
    n = sim.particles.local_size
    C = COMM.bcast(rng.normal(size=(dim, dim)))
    fields = [("affine", X @ C.T + 0.3)]
    if mapping == "shape" or shape == "linear":
        fields.append(("grid", rng.normal(size=X.shape)))
    worst, nulls = {}, 0
    for what, vloc in fields:
        L = np.zeros((n, dim * dim))
        transfer.velocity_gradient(sim.cache.idx, sim.cache.gw, np.ascontiguousarray(vloc), 0, L)
        T = L.copy()
        nulls = sim.filter.project(sim, sim.cache, T)
        worst[what] = np.abs(T - L).max() / np.abs(L).max()
        if what == "affine":
            worst["affine_is_C"] = np.abs(T - C.reshape(1, -1)).max() / np.abs(C).max()
    assert all_true(max(worst.values()) < 1e-12 and nulls > 0), (COMM.rank, worst, nulls)


@pytest.mark.parametrize("dim,shape", CASES)
def test_removed_part_exerts_no_nodal_force_and_projection_is_idempotent(dim, shape):
    # Claim: with the shape's mapping the filter is the V-weighted orthogonal projection
    # onto range(G^T): for random
    # particle tensors T, the nodal internal force of T - P T is zero (it lay in the null
    # space, eq. 106) and P P T = P T, both to round-off (1e-12 relative to the force of T);
    # P T != T, so the null space is not empty.
    sim, rng = _jittered(dim, shape)
    n = sim.particles.local_size
    T = rng.normal(size=(n, dim * dim))
    PT = T.copy()
    sim.filter.project(sim, sim.cache, PT)
    PPT = PT.copy()
    sim.filter.project(sim, sim.cache, PPT)

    def fint(stress):
        g = sim.assembly.assemble(sim.particles, sim.cache, stress=stress, mode=transfer.FORCES)
        return g[:, sim.assembly.o_fint:sim.assembly.o_fint + dim].copy()

    f_T, f_PT = fint(T), fint(PT)
    scale = COMM.allreduce(np.abs(f_T).max(), op=_max())
    df = COMM.allreduce(np.abs(f_T - f_PT).max(), op=_max()) / scale
    idem = np.abs(PPT - PT).max() / np.abs(PT).max()
    moved = np.abs(PT - T).max() / np.abs(T).max()
    assert all_true(df < 1e-12 and idem < 1e-12 and moved > 0.1), (df, idem, moved)


@pytest.mark.parametrize("dim,shape", CASES)
def test_closed_form_cell_projection_equals_the_householder_qr(dim, shape):
    # Claim: the closed-form column space of the cell mapping (nullspace_hats: span{1} in
    # 1D, span{(1,0),(0,1),(eta,xi)} in 2D) gives the same projection as the Householder QR
    # of the hat-gradient mapping, for random tensors, the state update of ``apply`` (strain
    # and F through h = I - F^-1) and a cell whose points coincide (rank 2): 1e-12
    # relative (both are orthogonal projections computed stably; measured ~1e-15).
    sim, rng = _jittered(dim, shape, "cell")
    with sim.particles.access("x") as x:
        if x.shape[0] > 1:  # one cell's points made coincident: the third direction is
            same = np.all(sim.grid.cell_of(x) == sim.grid.cell_of(x[:1]), axis=1)
            x[same] = x[0]  # dependent (rank 2 in 2D)
        sim.shape.evaluate(sim.grid, x, sim.cache, sim.particles)
    n = sim.particles.local_size
    T = rng.normal(size=(n, 2 * dim * dim))
    results = []
    for closed in (True, False):
        sim.filter.closed_form = closed
        PT = T.copy()
        nulls = sim.filter.project(sim, sim.cache, PT)
        state = sim.material.filtered_state  # F, and the small strain if the model has one
        with sim.particles.access(*state) as views:
            saved = [v.copy() for v in views]
        sim.filter.apply(sim, sim.cache)
        with sim.particles.access(*state) as views:
            results.append((PT, *[v.copy() for v in views], nulls))
            for v, v0 in zip(views, saved, strict=True):
                v[:] = v0
    worst = max(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
                for a, b in zip(results[0][:-1], results[1][:-1], strict=True))
    moved = np.abs(results[0][0] - T).max() / np.abs(T).max()
    assert all_true(worst < 1e-12 and moved > 0.1 and results[0][-1] == results[1][-1]), (
        worst, moved, results[0][-1], results[1][-1])


@pytest.mark.parametrize("shape", ["linear", "ugimp", "ddmp"])
def test_filtered_runs_agree_on_1_and_2_ranks(shape):
    # Claim: 1e-12 relative between 1 and 2 ranks with the filter on, in 2D at A = 0.1 where
    # particles cross the rank boundary (migrations > 0) and cells straddle it.
    opts = read_opts_file("mms_vibration_2d.opts")
    opts.pop("mpm_monitor")
    opts.update({"mms_amplitude": 0.1, "mpm_h": 1 / 16, "mpm_final_time": 0.006,
                 "mpm_shape": shape, "mpm_filter": "nullspace"})
    two = run_case(opts)
    f2 = two.gather_fields(["x", "v", "stress", "F"])
    migrated = COMM.allreduce(two.migrated)
    worst = 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(["x", "v", "stress", "F"])
        for k in ("x", "v", "stress", "F"):
            worst = max(worst, np.abs(f1[k] - f2[k]).max() / np.abs(f1[k]).max())
    worst = COMM.bcast(worst)
    assert all_true(worst < 1e-12 and migrated > 0), (worst, migrated)


def _max():
    from mpi4py import MPI

    return MPI.MAX


@pytest.mark.parametrize("shape,mapping", [("linear", "cell"), ("ugimp", "cell"),
                                           ("ugimp", "shape")])
def test_the_stress_filter_keeps_the_nodal_forces_and_leaves_f_alone(shape, mapping):
    # Claim (-mpm_filter_field stress, for history-stress models such as Tresca): the
    # filter projects the symmetric particle stresses onto range(V^1/2 B) per cell (B the
    # strain-displacement rows); for linear hats (cell mapping = the run's mapping) the
    # internal nodal force is unchanged to round-off (1e-12 relative), and so it is with
    # the shape's own mapping (uGIMP, 3 x 3 points per cell); the stress stays symmetric,
    # F is untouched, a random stress field changes (it had a null-space part) and a
    # second pass changes nothing (a projection).  uGIMP with the cell mapping (hats, not
    # the shape's gradients) is not force-neutral, so its force is not asserted.
    sim, rng = _jittered(2, shape, mapping)
    sim.filter.field = "stress"
    n = sim.particles.local_size
    with sim.particles.access("stress", "F") as (s, F):
        a = rng.normal(size=(n, 3))
        s[:] = np.stack([a[:, 0], a[:, 2], a[:, 2], a[:, 1]], axis=1)
        s0, F0 = s.copy(), F.copy()

    def fint():
        g = sim.assembly.assemble(sim.particles, sim.cache, mode=transfer.FORCES)
        return g[:, sim.assembly.o_fint:sim.assembly.o_fint + 2].copy()

    f0 = fint()
    sim.filter.apply(sim, sim.cache)
    f1 = fint()
    with sim.particles.access("stress", "F") as (s, F):
        s1 = s.copy()
        moved = np.abs(s - s0).max() / np.abs(s0).max()
        sym = np.abs(s[:, 1] - s[:, 2]).max()
        same_f = np.array_equal(F, F0)
    sim.filter.apply(sim, sim.cache)
    with sim.particles.access("stress") as s:
        idem = np.abs(s - s1).max() / np.abs(s1).max()
    df = COMM.allreduce(np.abs(f1 - f0).max(), op=_max()) / \
        COMM.allreduce(np.abs(f0).max(), op=_max())
    ok = moved > 0.1 and sym == 0.0 and same_f and idem < 1e-12 and \
        (df < 1e-12 or (shape, mapping) == ("ugimp", "cell"))
    assert all_true(ok), (df, moved, sym, same_f, idem)
