"""The Sainte-Monique spread on the reduced scene (options/sainte_monique_small.opts: the
full scene's slope and clay on a 2 m grid; docs/sainte_monique.md).  Run under mpiexec -n 2.

Stage 1 (implicit drained gravity loading) runs once per module; the stage-2 variants start
from its state as ``python -m petscmpm -mpm_stages ...`` does.
"""

from __future__ import annotations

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
    f = sim.gather_fields(["x", "X0", "stress", "plastic_shear_strain", "body"])
    ok, detail = e["kinetic"] <= 1e-6 * e["strain"], {"energies": e}
    if COMM.rank == 0:
        x, x0, syy = f["x"], f["X0"], f["stress"][:, 3]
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
    # toe erosion no particle moves more than 1 cm.  Measured: 0.52 mm (1 rank).
    _, state = stage1
    sim = _stage2(state, {"scene_excavation": None, "mpm_final_time": 6.0})
    d = _landslide(sim)["max_displacement_m"]
    assert all_true(d < 0.01 and sim.time == pytest.approx(6.0)), d
