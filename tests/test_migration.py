"""DMSwarm migration keeps every particle, whatever distance it moved."""

from __future__ import annotations

import re

import numpy as np
import pytest
from mpmtest import COMM, PYTHON, all_true, make_sim, read_opts_file, run_case, run_child
from petsc4py import PETSc

from petscmpm.errors import UserError


@pytest.mark.parametrize("dim", ["1", "2"])
def test_particles_crossing_two_rank_boundaries_on_3_ranks_are_kept(dim):
    # Claim: with owner ranks taken from the DMDA and a BASIC swarm, a jump across two rank
    # boundaries in one step loses and duplicates nothing (exact count and id set).
    rc, out, err = run_child(["mpiexec", "-n", "3", PYTHON, "tests/scripts/far_migration.py",
                              dim])
    m = re.search(r"FARMIGRATION n0=(\d+) n1=(\d+) moved=(\d+) misplaced=(\d+) ok=(\w+)", out)
    ok = rc == 0 and m is not None and m.group(5) == "True"
    print(out, err)
    assert all_true(ok), (rc, out[-2000:], err[-2000:])


def test_initial_displacement_across_the_rank_boundary_is_migrated_before_the_first_p2g():
    # Claim: particles that the case's initial state moves out of the cells they were
    # seeded in (wave_1d: 1 mm pulse at the rank boundary x = 1 m, here h = 1e-4 m, so up
    # to 10 cells) are sent to their owners at set-up, so every particle lies in its own
    # rank's cells before the first step (count 0 of misplaced particles, exactly), and
    # the run agrees with the 1-rank run (1e-12 relative, round-off).
    opts = {**read_opts_file("wave_1d.opts"), "mpm_h": 1e-4, "mpm_dt": 5e-8,
            "mpm_final_time": 2e-6}
    sim = make_sim(opts)
    start, end = sim.grid.owned_cells()
    with sim.particles.access("x") as x:
        c = sim.grid.cell_of(x)[:, 0]
        misplaced = int(np.sum((c < start[0]) | (c >= end[0])))
    moved = COMM.allreduce(sim.migrated)
    sim.run()
    two = sim.gather_fields(["x", "strain"])
    worst = 0.0
    if COMM.rank == 0:
        one = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(["x", "strain"])
        worst = max(np.abs(one[k] - two[k]).max() / np.abs(one[k]).max() for k in one
                    if k != "id")
    worst = COMM.bcast(worst)
    assert all_true(COMM.allreduce(misplaced) == 0 and moved > 0 and worst < 1e-12), (
        misplaced, moved, worst)


def test_a_particle_outside_its_ranks_grid_stops_the_p2g_on_every_rank():
    # Claim: a particle that reaches nodes outside its rank's ghosted grid (here moved five
    # cells into the neighbour without migration) is refused with its id on every rank,
    # instead of a write past the local array (heap corruption) or a hang.
    sim = make_sim({**read_opts_file("wave_1d.opts"), "mpm_h": 1e-2, "mpm_filter": "none"})
    with sim.particles.access("x", "id") as (x, ids):
        if COMM.rank == 0 and x.shape[0]:
            p = int(np.argmax(x[:, 0]))
            x[p, 0] += 5 * sim.grid.h
            moved_id = int(ids[p, 0])
        else:
            moved_id = -1
    moved_id = COMM.bcast(moved_id)
    with sim.particles.access("x") as x:
        sim.cache.resize(x.shape[0])
        sim.shape.evaluate(sim.grid, x, sim.cache, sim.particles)
    with pytest.raises(RuntimeError, match=f"particle id {moved_id} reaches nodes outside"):
        sim.assembly.assemble(sim.particles, sim.cache)


def test_four_oversubscribed_ranks_give_the_one_rank_answer():
    # Claim: the partition changes nothing but who computes: Sulsky's disks on 4 ranks (a
    # 2 x 2 layout on this 2-core machine: oversubscribed), through the impact at the centre
    # (t = 2 s at CFL 0.4, 117 steps: the disks have rebounded, their particles crossed both
    # rank boundaries) end with the 1-rank particle fields to round-off (measured 1.6e-14;
    # bound 1e-12 relative to each field's largest value, the issue's: sums over a node's
    # particles run in another order on another layout)
    import shutil
    import tempfile

    import h5py

    tmp = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None)
    runs = {}
    for n in (1, 4):
        runs[n] = run_child(["mpiexec", "-n", str(n), PYTHON, "-m", "petscmpm",
                             "-options_file", "options/colliding_disks.opts",
                             "-mpm_final_time", "2.0", "-mpm_cfl", "0.4", "-mpm_monitor", "0",
                             "-mpm_output", f"{tmp}/disks{n}", "-mpm_output_fields",
                             "v,stress,F"])
    worst, why = None, None
    if COMM.rank == 0:
        try:
            fields = {}
            for n, (rc, out, err) in runs.items():
                assert rc == 0, (n, out[-2000:], err[-2000:])
                with h5py.File(f"{tmp}/disks{n}.h5", "r") as f:
                    last = f["particles"][sorted(f["particles"])[-1]]
                    fields[n] = {k: last[k][...] for k in ("id", "points", "v", "stress", "F")}
            assert np.array_equal(fields[1]["id"], fields[4]["id"])
            worst = max(float(np.abs(fields[4][k] - fields[1][k]).max()
                              / max(np.abs(fields[1][k]).max(), 1e-300))
                        for k in ("points", "v", "stress", "F"))
        except Exception as err:  # every rank must reach the bcast
            why = repr(err)
        shutil.rmtree(tmp, ignore_errors=True)
    worst, why = COMM.bcast((worst, why))
    PETSc.Sys.Print(f"\n4 ranks vs 1: largest relative difference {worst}")
    assert all_true(why is None and worst <= 1e-12), why


@pytest.mark.parametrize("opts", ["colliding_disks.opts", "mms_vibration_3d.opts"])
def test_the_owned_box_shortcut_gives_the_owners_of_the_cell_division(opts):
    # Claim: the classification's shortcut (a particle strictly inside the rank's owned
    # cells shrunk by 1e-9 h is this rank's, no division) gives exactly the owners of the
    # division (x - lo) / h for every particle, including points on cell and rank
    # boundaries and 1e-12 m either side of them (2 ranks, 2D and 3D; exact equality).
    from petscmpm.particles import _classify

    o = read_opts_file(opts)
    o.pop("mpm_monitor", None)
    g = make_sim(o).grid
    rng = np.random.default_rng(COMM.rank)
    n = 100_000
    x = g.lo + rng.random((n, g.dim)) * (g.hi - g.lo)
    x[: n // 2] = g.lo + rng.integers(0, max(g.ncells) + 1, size=(n // 2, g.dim)) * g.h
    x[: n // 4] += rng.choice([-1.0, 1.0], size=(n // 4, g.dim)) * 1e-12
    x = np.clip(x, g.lo, g.hi)
    ncells = np.asarray(g.ncells, dtype=np.int64)
    start, end = g.owned_cells()
    fast, slow = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    rf = _classify(x, g.lo, g.hi, g.h, ncells, g.cell_rank_offset, COMM.rank,
                   g.lo + start * g.h + 1e-9 * g.h, g.lo + end * g.h - 1e-9 * g.h, fast)
    rs = _classify(x, g.lo, g.hi, g.h, ncells, g.cell_rank_offset, COMM.rank,
                   g.hi + 1.0, g.lo - 1.0, slow)  # an empty box: every particle divides
    home = float(np.mean(fast == COMM.rank))
    assert all_true(rf == rs and np.array_equal(fast, slow) and 0.2 < home < 0.8), (rf, rs)


@pytest.mark.parametrize("fused", ["true", "false"])
@pytest.mark.parametrize("ranks", [1, 2])
def test_a_particle_thrown_out_of_the_grid_is_caught_after_a_fused_g2p(fused, ranks):
    # Claim: the fused G2P counts the new positions outside the rank's home box, and the
    # migration's classification skips its pass only when that count is 0: a particle
    # thrown out of the grid in one step (Sulsky's disks, the rightmost particle put 0.1 h
    # from the right edge at 5 m/s, within the CFL limit: it leaves in the second 4.3 ms
    # step) still stops the run naming it, on 1 and 2 ranks, fused or not (exact id).
    comm = None if ranks == 2 else PETSc.COMM_SELF
    if ranks == 1 and COMM.rank == 1:
        return
    opts = {**read_opts_file("colliding_disks.opts"), "mpm_outside": "stop",
            "mpm_fused_kernels": fused, "mpm_monitor": 0, "mpm_max_steps": 3}
    sim = make_sim(opts, comm=comm)
    mpi = COMM if ranks == 2 else PETSc.COMM_SELF.tompi4py()
    with sim.particles.access("x", "v", "id") as (x, v, ids):
        best = (float(x[:, 0].max()), int(ids[np.argmax(x[:, 0]), 0])) if x.shape[0] \
            else (-1.0, -1)
        thrown = max(mpi.allgather(best))[1]
        mine = np.flatnonzero(ids[:, 0] == thrown)
        x[mine, 0] = sim.grid.hi[0] - 0.1 * sim.grid.h
        v[mine, 0] = 5.0
    with pytest.raises(UserError, match=f"particle id {thrown} left the grid at step 2,"):
        sim.run()


def test_fused_and_cached_runs_migrate_the_same_particles():
    # Claim: the skipped classification passes leave the migrations as they were: the
    # colliding disks through the impact on 2 ranks (t = 2 s, 1158 steps: the disks meet
    # on the rank boundary) migrate the same number of particles fused and cached
    # (exact), and a nonzero one.
    counts = [run_case({**read_opts_file("colliding_disks.opts"), "mpm_final_time": 2.0,
                        "mpm_monitor": 0, "mpm_fused_kernels": f}).migrated
              for f in ("true", "false")]
    assert all_true(counts[0] == counts[1] > 0), counts
