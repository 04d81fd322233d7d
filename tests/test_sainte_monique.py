"""The Sainte-Monique spread on the reduced scene (options/sainte_monique_small.opts: the
full scene's slope and clay on a 2 m grid; docs/sainte_monique.md).  Run under mpiexec -n 2.

Stage 1 (implicit drained gravity loading) runs once per module; the stage-2 variants start
from its state as ``python -m petscmpm -mpm_stages ...`` does.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from mpmtest import COMM, all_true, collect, options, read_opts_file
from petsc4py import PETSc

from petscmpm.io import checkpoint
from petscmpm.options import OptionReader
from petscmpm.simulation import Simulation

BASE = {k: v for k, v in read_opts_file("sainte_monique_small.opts").items()
        if k != "mpm_stages"}
DRAINED = read_opts_file("sainte_monique_drained.opts")
UNDRAINED = read_opts_file("sainte_monique_undrained.opts")
H_SLOPE = 26.7 - 10.0  # slope height [m]
CREST, TOE = 100.0, 137.5
GAMMA, GAMMA_W = 1631.0 * 9.81, 1000.0 * 9.81  # unit weights of the clay and the water


def _stage1(comm=None):
    collect()
    with options({**BASE, **DRAINED}) as db:
        sim = Simulation(OptionReader(db), comm=comm)
        sim.run()
    return sim


def _stage2(state, changes, comm=None):
    """Stage 2 from stage 1's ``state`` with options ``changes`` (None drops one)."""
    opts = {**BASE, **UNDRAINED, **changes}
    opts = {k: v for k, v in opts.items() if v is not None}
    collect()
    with options(opts) as db:
        sim = Simulation(OptionReader(db), comm=comm, handoff=state)
        sim.run()
    return sim


@pytest.fixture(scope="module")
def stage1():
    sim = _stage1()
    return sim, checkpoint.collect(sim)


def test_drained_gravity_loading_ends_in_equilibrium_under_the_overburden(stage1):
    # Claims (issue 16): after stage 1 the slope is at rest (kinetic energy below 1e-6 of
    # the strain energy), no crust particle has yielded, and the vertical effective stress
    # of the bottom row of cells more than two slope heights from the crest and the toe is
    # the overburden: sigma'_v = gamma (z_s - z_w) + (gamma - gamma_w)(z_w - z) with the
    # water table z_w = 10 m, within 2 %.  The stress of uGIMP with 2 x 2 particles is
    # constant per cell, so the comparison is the cell's mean against the overburden at
    # its centre z = h/2 in the reference configuration (a particle against its own depth
    # would differ by gamma' h/4, 1-5 %); measured 0.97 % (plateau) and 0.03 % (river flat).
    sim, _ = stage1
    e = sim.energies()
    f = sim.gather_fields(["X0", "stress", "plastic_shear_strain", "body"])
    ok, detail = e["kinetic"] <= 1e-6 * e["strain"], {"energies": e}
    if COMM.rank == 0:
        x0, syy = f["X0"], f["stress"][:, 3]
        crust = [b.name for b in sim.case.bodies].index("crust")
        yielded = int(np.sum(f["plastic_shear_strain"][f["body"][:, 0] == crust] > 0))
        h = sim.h
        bottom = x0[:, 1] < h
        for name, sel, zs in (("plateau", x0[:, 0] < CREST - 2 * H_SLOPE, 26.7),
                              ("river flat", x0[:, 0] > TOE + 2 * H_SLOPE, 10.0)):
            z = h / 2
            over = GAMMA * max(zs - 10.0, 0.0) + (GAMMA - GAMMA_W) * (min(zs, 10.0) - z)
            rel = abs(-syy[bottom & sel].mean() - over) / over
            detail[name] = rel
            ok = ok and rel < 0.02 and np.sum(bottom & sel) > 20
        detail["crust_yielded"] = yielded
        ok = ok and yielded == 0
    assert all_true(COMM.bcast(ok)), COMM.bcast(detail)


def _landslide(sim):
    return sim.summary["landslide"]


def test_without_the_erosion_the_undrained_slope_stays_put(stage1):
    # Claim (issue 16): the switch to the undrained Tresca clay (total stress: the pore
    # pressure added) keeps the slope in place: over 5 s of explicit dynamics without the
    # toe erosion no particle moves more than 1 cm.  Measured: 0.52 mm (2 ranks).
    _, state = stage1
    sim = _stage2(state, {"scene_excavation": None, "mpm_final_time": 6.0})
    d = _landslide(sim)["max_displacement_m"]
    PETSc.Sys.Print(f"\nno erosion: max displacement {d * 1e3:.2f} mm over 5 s")
    assert all_true(d < 0.01 and sim.time == pytest.approx(6.0)), d


def _history_at(path, t):
    """The landslide history row (dict of floats) nearest to time ``t`` (rank 0's file;
    an error there is told to every rank, which then fail together)."""
    row = None
    if COMM.rank == 0:
        try:
            with open(path) as fh:
                rows = list(csv.DictReader(fh))
            row = {k: float(v) for k, v in
                   min(rows, key=lambda r: abs(float(r["time"]) - t)).items()}
        except (OSError, KeyError, ValueError) as e:
            row = f"history {path}: {e!r}"
    row = COMM.bcast(row)
    assert all_true(isinstance(row, dict)), row
    return row


@pytest.fixture(scope="module")
def reference(stage1, tmp_path_factory):
    """The reference clay (S_t = 25, beta = 0.17) to t = 22 s (21 s after the erosion),
    with its history."""
    path = str(tmp_path_factory.mktemp("sm") / "ref.csv") if COMM.rank == 0 else None
    path = COMM.bcast(path)
    sim = _stage2(stage1[1], {"mpm_final_time": 22.0, "landslide_history": path})
    return _landslide(sim), path


def test_the_erosion_triggers_a_retrogressive_failure_of_the_sensitive_clay(reference):
    # Claim (issue 16): with the reference clay the toe erosion triggers a failure that
    # retrogresses at least 3 slope heights (50.1 m) inland of the crest.  Measured (2
    # ranks, the principal Tresca surface of the stage file): 93.5 m at 21 s after the cut,
    # 99.5 m (the whole plateau of the reduced scene) by 40 s; peak moving-mass speed 5.2
    # m/s (the seed: about 4 m/s; asserted 3-8).  The in-plane surface gave 53.5 m at 21 s.
    ls, _ = reference
    PETSc.Sys.Print(f"\nreference: retrogression {ls['retrogression_m']:.1f} m, peak "
                    f"{ls['peak_velocity']:.2f} m/s at 21 s after the cut")
    assert all_true(ls["retrogression_m"] >= 3 * H_SLOPE
                    and 3.0 < ls["peak_velocity"] < 8.0), ls


def test_a_stiff_clay_does_not_fail_retrogressively(stage1):
    # Claim (issue 16): the same erosion in a clay that does not soften (S_t = 1) gives no
    # retrogressive failure: the retrogression stays below half a slope height (8.35 m)
    # over the same 21 s.  Measured (2 ranks): 0.0 m.
    _, state = stage1
    sim = _stage2(state, {"mpm_final_time": 22.0, "body_clay_tresca_sensitivity": 1,
                          "body_clay_tresca_xi95": None,
                          "body_clay_tresca_band_thickness": None})
    ls = _landslide(sim)
    PETSc.Sys.Print(f"\nS_t = 1: retrogression {ls['retrogression_m']:.2f} m")
    assert all_true(ls["retrogression_m"] < 0.5 * H_SLOPE), ls


def test_the_strain_rate_effect_shortens_the_runout(stage1, reference):
    # Claim (issue 16): beta = 0.17 gives less run-out than beta = 0.  On the reduced scene
    # the debris of both reaches the far wall (102.5 m beyond the toe) about 19 s after the
    # erosion, so the run-outs are compared 11 s after it: measured (2 ranks) 52.0 m with
    # beta = 0.17 against 79.9 m without the rate effect (asserted < 0.8x).
    _, state = stage1
    sim = _stage2(state, {"mpm_final_time": 12.0, "body_clay_tresca_beta": 0,
                          "body_clay_tresca_rate_ref": None})
    slow = _history_at(reference[1], 12.0)
    fast = _landslide(sim)["runout_m"]
    PETSc.Sys.Print(f"\nrun-out 11 s after the cut: beta = 0.17 {slow['runout']:.1f} m, "
                    f"beta = 0 {fast:.1f} m")
    assert all_true(slow["runout"] < 0.8 * fast), (slow, fast)


def test_one_and_two_ranks_agree_on_the_retrogression(stage1, reference):
    # Claim (issue 16): the run on 1 rank gives the retrogression of the run on 2 ranks to
    # the grid spacing.  The kernels are rank-independent to round-off, but the softening
    # failure amplifies round-off differences (the ghost sums add in another order), so
    # the particle fields only agree; compared 9 s after the erosion (onset plus 3 s):
    # measured 26.5 m on both.
    ls1 = None
    collect()  # every rank, before rank 0 runs alone
    if COMM.rank == 0:
        try:
            s1 = _stage1(comm=PETSc.COMM_SELF)
            ls1 = _landslide(_stage2(checkpoint.collect(s1), {"mpm_final_time": 10.0},
                                     comm=PETSc.COMM_SELF))
        except Exception as e:  # noqa: BLE001 - told to rank 1, which would wait forever
            ls1 = f"the 1-rank run failed: {e!r}"
    ls1 = COMM.bcast(ls1)
    assert all_true(isinstance(ls1, dict)), ls1
    two = _history_at(reference[1], 10.0)
    PETSc.Sys.Print(f"\nretrogression 9 s after the cut: 1 rank {ls1['retrogression_m']:.1f}"
                    f" m, 2 ranks {two['retrogression']:.1f} m")
    assert all_true(abs(ls1["retrogression_m"] - two["retrogression"]) <= 2.0
                    and ls1["retrogression_m"] > 5.0), (ls1, two)
