"""Fused explicit kernels (petscmpm/fused.py): the shape functions evaluated inside P2G and
G2P give the particle fields of the cached path, on 1 and 2 ranks, for every tensor shape."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, read_opts_file, run_case
from petsc4py import PETSc

from petscmpm.errors import BlowUpError

FIELDS = ["x", "v", "F", "stress"]
# Sulsky's colliding disks to just after the impact (t = 2.5 s, 580 steps): the disks meet
# on the rank boundary of 2 ranks, particles change rank and leave their cells
DISKS = {**read_opts_file("colliding_disks.opts"), "mpm_final_time": 2.5}
# an elastic column under self-weight on rollers: body forces and the stencils that the
# B-splines' and GIMP's boundary treatment folds at the walls and base; 60 steps
COLUMN = {**read_opts_file("column_self_weight_explicit.opts"), "mpm_max_steps": 60,
          "mpm_monitor": 0}

# the disks in neo-Hookean (the material pass after the fused G2P)
NEO_DISKS = {**DISKS, "mpm_material": "neo_hookean"}
NAMES = {id(DISKS): "disks", id(COLUMN): "column", id(NEO_DISKS): "neo-disks"}


def _difference(opts, comm=None):
    """Largest relative difference, field by field (scaled by the field's largest value),
    between the fused and the cached run (on every rank: the value of rank 0)."""
    runs = [run_case({**opts, "mpm_fused_kernels": f}, comm=comm) for f in ("true", "false")]
    fields = [s.gather_fields(FIELDS) for s in runs]
    assert runs[0].stepper.fused and not runs[1].stepper.fused
    worst = 0.0
    if (comm or COMM).rank == 0:
        for name in FIELDS:
            a, b = fields[0][name], fields[1][name]
            scale = max(np.abs(b).max(), 1e-300)
            worst = max(worst, float(np.abs(a - b).max() / scale))
    return worst


CASES = [("linear", "flip", DISKS), ("linear", "apic", DISKS), ("ugimp", "blend", DISKS),
         ("bspline2", "apic", DISKS), ("bspline3", "pic", DISKS), ("cpgimp", "flip", DISKS),
         ("ugimp", "flip", COLUMN), ("bspline2", "apic", COLUMN), ("cpgimp_stretch", "flip",
                                                                     COLUMN),
         ("bspline2", "apic", NEO_DISKS), ("linear", "flip", NEO_DISKS),
         ("cpdi1", "flip", DISKS), ("cpdi1", "blend", COLUMN), ("cpdi1", "pic", NEO_DISKS)]


# 3D (petscmpm.fused3d): the vibration MMS at a large amplitude (particles cross the z
# split of 2 ranks) and the column under self-weight as a 3D column (the folded stencils at
# the walls and base, body forces from the grid's mass), linear elastic
VIB3D = {**read_opts_file("mms_vibration_3d.opts"), "mms_amplitude": 0.1, "mpm_h": 1 / 8,
         "mpm_monitor": 0}
COLUMN3D = {**COLUMN, "mpm_dim": 3, "mpm_max_steps": 30, "mpm_material": "linear_elastic"}
NAMES.update({id(VIB3D): "vibration-3d", id(COLUMN3D): "column-3d"})
CASES += [("linear", "flip", VIB3D), ("linear", "apic", VIB3D), ("ugimp", "blend", VIB3D),
          ("bspline2", "apic", VIB3D), ("bspline3", "pic", VIB3D), ("ugimp", "flip", COLUMN3D),
          ("bspline2", "apic", COLUMN3D)]


@pytest.mark.parametrize("shape,update,base", CASES,
                         ids=[f"{s}-{u}-{NAMES[id(b)]}"
                              for s, u, b in CASES])
def test_fused_kernels_give_the_cached_fields(shape, update, base):
    # Claim: the fused kernels do the cached path's operations in the same order, so the
    # fields agree to round-off on 2 ranks and on 1 (measured 0: bit-identical, except
    # APIC with the B-splines, whose D_p the fused P2G sums direction by direction: 6e-15
    # (disks), 1.4e-14 (column), 1.1e-14 (neo-Hookean disks); bound 1e-12 relative, the
    # issue's)
    opts = {**base, "mpm_shape": shape, "mpm_velocity_update": update}
    two = _difference(opts)
    one = COMM.bcast(_difference(opts, comm=PETSc.COMM_SELF) if COMM.rank == 0 else None)
    PETSc.Sys.Print(f"\nfused vs cached, {shape} {update}: {two:.1e} (2 ranks), "
                    f"{one:.1e} (1 rank)")
    assert all_true(two <= 1e-12 and one <= 1e-12)


def test_fused_kernels_are_not_used_where_the_step_needs_the_cache():
    # Claim: anti-locking (reads the cache in the material pass) keeps the cached path
    sim = run_case({**DISKS, "mpm_max_steps": 2, "mpm_antilocking": "cell"})
    assert all_true(not sim.stepper.fused)
    # CPDI1's fused kernels have no affine part (APIC's D_p over 16 entries: the cache),
    # CPDI2's corners move with the grid
    for shape, update in (("cpdi1", "apic"), ("cpdi2", "flip")):
        sim = run_case({**DISKS, "mpm_max_steps": 2, "mpm_shape": shape,
                        "mpm_velocity_update": update})
        assert all_true(not sim.stepper.fused)


def test_fused_g2p_updates_linear_elasticity_only_where_it_is_faster():
    # Claim: a plane-strain linear-elastic run with the linear hat and FLIP (the disks)
    # takes the G2P that also updates F, strain and stress (its fields are the cached
    # path's: the cases above); APIC, the B-splines, the neo-Hookean solid and the Tresca
    # clay keep the separate material pass (slower fused: docs/performance.md)
    kinds = {}
    for name, extra in [("plain", {}), ("apic", {"mpm_velocity_update": "apic"}),
                        ("bspline2", {"mpm_shape": "bspline2"}),
                        ("neo", {"mpm_material": "neo_hookean"}),
                        ("tresca", {"mpm_material": "tresca"})]:
        sim = run_case({**DISKS, "mpm_max_steps": 2, **extra})
        kinds[name] = (bool(sim.stepper.fused), sim.stepper.fused_material is not None)
    assert all_true(kinds == {"plain": (True, True), "apic": (True, False),
                              "bspline2": (True, False), "neo": (True, False),
                              "tresca": (True, False)})


@pytest.mark.parametrize("fused", ["true", "false"])
@pytest.mark.parametrize("stretch", [3.0, 4.5, 5.5])
def test_cpdi1_reach_check_names_the_particle_stretched_past_it(fused, stretch):
    # Claim: a domain corner more than -mpm_cpdi_reach cells from its particle's cell stops
    # the step with that particle's id, on the fused path (whose shortcut skips the corners'
    # cells when |r1| + |r2| < reach h) as on the cached one.  At ppc 2 the half vectors
    # are h/4 and the centres at 1/4 and 3/4 of a cell, so F = s I puts the corners s/4
    # cells from the centre: reach 1 holds up to s = 5 (3/4 + 5/4 = 2), the shortcut takes
    # s < 4; s = 4.5 passes the exact test (and the P2G's stretched-domain path: the
    # domain is 2.25 cells wide), s = 5.5 fails it.
    opts = {**DISKS, "mpm_shape": "cpdi1", "mpm_ppc": 2, "mpm_cpdi_reach": 1, "mpm_max_steps": 1,
            "mpm_fused_kernels": fused, "mpm_monitor": 0}
    sim = make_sim(opts)
    with sim.particles.access("F", "id") as (F, ids):
        mine = -1
        if COMM.rank == 0 and F.shape[0]:
            p = F.shape[0] // 2
            F[p, 0] = F[p, 3] = stretch
            mine = int(ids[p, 0])
    stretched = COMM.bcast(mine)
    if stretch < 5:
        sim.run()
        assert all_true(sim.summary["steps"] == 1)
    else:
        with pytest.raises(BlowUpError, match=f"particle id {stretched} has a domain corner"):
            sim.run()
