"""Dynamic load balancing (petscmpm/balance.py): the ranks' particle counts follow the
moving mass, and the answer does not depend on who computes."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, PYTHON, all_true, read_opts_file, run_case, run_child
from petsc4py import PETSc

from petscmpm.balance import split_slabs
from petscmpm.errors import UserError

# the 2D collapse on a coarse grid: 0.2 m x 0.2 m of sand at h = 0.01 m, 2 x 2 particles
# per cell (1600 particles), 0.15 s of collapse (the front runs about 0.1 m)
COLLAPSE = {**read_opts_file("collapse_2d.opts"), "mpm_h": "0.01", "mpm_final_time": "0.15",
            "mpm_monitor": "0"}


def test_slab_cuts_put_every_rank_within_one_slab_of_the_mean():
    # Claim: the prefix-sum cut gives each of P ranks the mean count to within the largest
    # slab's count, every rank at least the stencil's width of nodes, and node counts that
    # sum to the grid's (cells + 1)
    rng = np.random.default_rng(3)
    for parts in (2, 3, 5):
        counts = np.zeros(60)
        counts[10:25] = rng.integers(50, 150, 15)  # a dense mass on a quarter of the grid
        sizes = split_slabs(counts, parts, 2)
        assert sizes.sum() == 61 and sizes.min() >= 2
        cuts = np.concatenate([[0], np.cumsum(sizes)])
        loads = [counts[cuts[k]:min(cuts[k + 1], 60)].sum() for k in range(parts)]
        assert max(loads) - counts.sum() / parts <= counts.max()
    # an empty grid or too few nodes for the stencil
    assert split_slabs(np.zeros(9), 2, 2).sum() == 10
    assert split_slabs(np.ones(3), 3, 2) is None


@pytest.mark.parametrize("weight", ["particles", "time"])
def test_balancing_changes_nothing_but_who_computes(weight):
    # Claim: a collapsing column balanced every 10 steps (tolerance 1.05) ends with the
    # particle fields of the same run without balancing to round-off (bound 1e-12 relative
    # to each field's largest value: the partition only changes the order of the sums over
    # a node's particles, as between rank counts, tests/test_migration.py), and every
    # rebalance leaves the largest rank's count within 1.25 of the mean (a layout along one
    # axis: within one cell slab of the mean, the slabs here a few % of the particles).
    # Weighed by measured time the cuts follow the compute seconds, not the counts: the
    # same fields, and at least one rebalance (the 1.25 bound is the counts' promise)
    names = ["x", "v", "stress", "F"]
    plain = run_case(COLLAPSE)
    ref = plain.gather_fields(names)
    before = plain.summary
    bal = run_case({**COLLAPSE, "mpm_balance_interval": "10", "mpm_balance_tolerance": "1.05",
                    "mpm_balance_weight": weight})
    got = bal.gather_fields(names)
    s = bal.summary["balance"]
    after = [h["after"] for h in s["history"] if h["after"] is not None]
    worst = 0.0
    if COMM.rank == 0:
        assert np.array_equal(ref["id"], got["id"])
        worst = max(float(np.abs(got[k] - ref[k]).max() / max(np.abs(ref[k]).max(), 1e-300))
                    for k in names)
    worst = COMM.bcast(worst)
    PETSc.Sys.Print(f"\n{COMM.size} ranks, {weight}: {s['rebalances']} rebalances in "
                    f"{bal.step_count} steps ({s['rebalance_wall_s']:.3f} s), imbalance before "
                    f"{s['history'][0]['imbalance']:.3f}, after {after}, largest difference "
                    f"{worst:.3g}; wall {before['wall_time_s']:.2f} -> "
                    f"{bal.summary['wall_time_s']:.2f} s")
    assert bal.step_count == plain.step_count
    assert worst <= 1e-12
    if COMM.size > 1:
        assert s["rebalances"] >= 1 and (weight == "time" or max(after) <= 1.25)


def test_three_oversubscribed_ranks_balance_to_the_one_rank_answer():
    # Claim: the same on 3 ranks (a child run, oversubscribed on this 2-core machine, so
    # 0.03 s of collapse only, 227 steps: rebalanced at step 10 from all particles on one
    # rank (imbalance 3), the column then slumping across the new boundaries; the balanced
    # ranges cut the grid along one axis): the final particles equal the 1-rank run's (on
    # rank 0, in process) to round-off (1e-12, as above) and each rebalance ends within
    # 1.25 of the mean
    import json
    import shutil
    import tempfile

    import h5py

    from petscmpm.io.xdmf import xdmf_array

    names = ("points", "v", "stress")
    short = {**COLLAPSE, "mpm_final_time": "0.03"}
    tmp = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None)
    args = [f"-{k}" if v == "" else f"-{k} {v}" for k, v in short.items()]
    rc, out, err = run_child(["mpiexec", "-n", "3", PYTHON, "-m", "petscmpm",
                              *" ".join(args).split(), "-mpm_output", f"{tmp}/c3",
                              "-mpm_output_fields", "v,stress", "-mpm_summary",
                              f"{tmp}/c3.json", "-mpm_balance_interval", "10",
                              "-mpm_balance_tolerance", "1.05"], timeout=600)
    worst, after, why = None, None, None
    if COMM.rank == 0:
        try:
            assert rc == 0, (out[-2000:], err[-2000:])
            one = run_case(short, comm=PETSc.COMM_SELF).gather_fields(["x", "v", "stress"])
            with h5py.File(f"{tmp}/c3.h5", "r") as f:
                last = f["particles"][sorted(f["particles"])[-1]]
                three = {k: last[k][...] for k in ("id", *names)}
            assert np.array_equal(one["id"][:, 0], three["id"])
            ref = {k: xdmf_array(one[n], 2) for k, n in zip(names, ("x", "v", "stress"),
                                                             strict=True)}
            worst = max(float(np.abs(three[k] - ref[k]).max()
                              / max(np.abs(ref[k]).max(), 1e-300)) for k in names)
            with open(f"{tmp}/c3.json") as fh:
                hist = json.load(fh)["balance"]["history"]
            after = [h["after"] for h in hist if h["after"] is not None]
        except Exception as exc:  # every rank must reach the bcast
            why = repr(exc)
        shutil.rmtree(tmp, ignore_errors=True)
    worst, after, why = COMM.bcast((worst, after, why))
    PETSc.Sys.Print(f"\n3 balanced ranks vs 1: largest relative difference {worst}, "
                    f"imbalance after each rebalance {after}")
    assert all_true(why is None and worst <= 1e-12 and after and max(after) <= 1.25), why


@pytest.mark.parametrize("extra,message", [
    ({"mpm_balance_interval": "10", "mpm_balance_tolerance": "0.9"},
     "option -mpm_balance_tolerance: value '0.9' is not allowed"),
    ({"mpm_balance_interval": "10", "mpm_stepper": "implicit"},
     "option -mpm_balance_interval: value 10 is not allowed with -mpm_stepper implicit"),
    ({"mpm_balance_tolerance": "1.5"}, "mpm_balance_tolerance"),
], ids=["tolerance-below-1", "implicit", "tolerance-without-interval"])
def test_bad_balance_options_are_one_line_errors(extra, message):
    opts = {**COLLAPSE, **extra}
    if extra.get("mpm_stepper") == "implicit":
        for k in ("mpm_velocity_update", "mpm_cfl", "mpm_monitor"):
            opts.pop(k, None)
    with pytest.raises(UserError, match=message) as err:
        run_case(opts)
    assert "\n" not in str(err.value)


def test_a_balanced_run_restarts_bit_identical_on_its_ranges():
    # Claim: a checkpoint records the balanced ownership ranges; a restart on the same
    # ranks builds its grid on them, takes back its own rows and continues bit for bit
    # where the uninterrupted balanced run ends (the even split would move the particles:
    # round-off only).  Rebalanced at step 10 (all particles on one rank before), stopped
    # at the checkpoint of step 100, continued to step 200 with the balancing still on.
    import os
    import shutil
    import tempfile

    tmp = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None)
    opts = {**COLLAPSE, "mpm_balance_interval": "10", "mpm_balance_tolerance": "1.05",
            "mpm_max_steps": "200", "mpm_checkpoint_interval": "100"}
    names = ["x", "v", "stress", "F"]
    full = run_case({**opts, "mpm_checkpoint": os.path.join(tmp, "a")})
    ref = COMM.bcast(full.gather_fields(names))
    run_case({**opts, "mpm_checkpoint": os.path.join(tmp, "b"), "mpm_max_steps": "100"})
    cont = run_case({**opts, "mpm_checkpoint": os.path.join(tmp, "c"),
                     "mpm_restart": os.path.join(tmp, "b-100.h5")})
    got = COMM.bcast(cont.gather_fields(names))
    same = all(np.array_equal(ref[k], got[k]) for k in ref) and cont.step_count == 200
    ranges = [list(r) for r in cont.grid.da.getOwnershipRanges()]
    PETSc.Sys.Print(f"\nrestart of a balanced run: bit-identical {same}, ranges {ranges}, "
                    f"rebalances before/after the restart {full.balance.rebalances}/"
                    f"{cont.balance.rebalances}")
    if COMM.rank == 0:
        shutil.rmtree(tmp, ignore_errors=True)
    assert all_true(same)


def test_per_rank_output_follows_the_moving_blocks():
    # Claim: with -mpm_output_layout per_rank a rebalance moves every rank's grid block;
    # each grid output names the mesh of the block it was written on (grid_mesh, then
    # grid_mesh_1, ...), the XDMF index points at those meshes with their sizes, and the
    # merged grid of every step carries the particles' total mass (partition of unity,
    # round-off 1e-12)
    import os
    import shutil
    import tempfile
    import xml.etree.ElementTree as ET

    import h5py

    from petscmpm.convert import steps
    from petscmpm.io.per_rank import pieces

    tmp = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None)
    stem = os.path.join(tmp, "c")
    sim = run_case({**COLLAPSE, "mpm_balance_interval": "10", "mpm_balance_tolerance": "1.05",
                    "mpm_max_steps": "60", "mpm_output": stem, "mpm_output_interval": "5",
                    "mpm_output_layout": "per_rank"})
    with sim.particles.access("mass") as m:
        total = COMM.allreduce(float(m.sum()))
    why = None
    if COMM.rank == 0:
        try:
            meshes = set()
            for name in pieces(stem):
                with h5py.File(name, "r") as f:
                    for key in f["grid"]:
                        mesh = f["grid"][key].attrs["mesh"]
                        meshes.add(mesh)
                        assert f[mesh]["points"].shape[0] == f["grid"][key]["mass"].shape[0]
            assert {"grid_mesh", "grid_mesh_1"} <= meshes, meshes
            for g in ET.parse(stem + "_grid.xdmf").iter("DataItem"):
                path = g.text.split(":", 1)[1]
                if "mesh" in path:
                    with h5py.File(os.path.join(tmp, g.text.split(":", 1)[0]), "r") as f:
                        assert path in f, path
            for key, _t, _p, _d, _gp, gd in steps(stem, grid=True):
                assert abs(gd["mass"].sum() - total) <= 1e-12 * total, (key, gd["mass"].sum())
        except Exception as exc:  # every rank must reach the bcast
            why = repr(exc)
        shutil.rmtree(tmp, ignore_errors=True)
    why = COMM.bcast(why)
    assert all_true(why is None), why
