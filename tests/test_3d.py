"""Three dimensions (issue 21): the 3D vibration MMS, rank independence, the 3D shapes'
partition of unity next to rank boundaries, 3D output and the one-line refusals."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
from mpi4py.MPI import MAX
from mpmtest import (
    COMM,
    PYTHON,
    all_true,
    fitted_rate,
    make_sim,
    read_opts_file,
    run_case,
    run_child,
)
from petsc4py import PETSc

from petscmpm.steppers.frames import evaluate_shapes

BASE = read_opts_file("mms_vibration_3d.opts")
BASE.pop("mpm_monitor", None)
SHAPES_3D = ("linear", "ugimp", "bspline2", "bspline3")


def test_vibration_3d_small_amplitude_displacement_rate_at_least_1_8():
    # Claim (issue 21; seed eq. 148-151 per component): with A = 1e-4 no particle crosses a
    # cell and linear MPM converges at (at least) second order in displacement, as in 1D/2D.
    # Measured: 2.96e-5, 5.19e-6, 4.96e-7 at h = 1/4, 1/8, 1/16 (fitted rate 2.95: the end
    # time is a full period, where u_x and u_y cross zero); 1.8 as the 1D test allows.
    hs = [1 / 4, 1 / 8, 1 / 16]
    errs = [run_case({**BASE, "mpm_h": h}).summary["errors"]["displacement_rms"] for h in hs]
    rate = fitted_rate(hs, errs)
    PETSc.Sys.Print(f"\n3D linear: errors {errs}, fitted displacement rate {rate:.3f}")
    assert all_true(rate >= 1.8), (rate, errs)


@pytest.mark.parametrize("shape", SHAPES_3D)
def test_3d_one_and_two_ranks_give_the_same_particle_fields(shape):
    # Claim: the 3D decomposition (1 x 1 x 2 ranks: z split) changes only the order of
    # floating-point sums: particle fields agree to 1e-12 relative (measured 3-4e-15).
    # A = 0.1 makes particles cross the rank boundary (asserted: migrations > 0).
    opts = {**BASE, "mms_amplitude": 0.1, "mpm_h": 1 / 8, "mpm_shape": shape,
            "mpm_final_time": 0.01}
    names = ["x", "v", "stress", "F"]
    two = run_case(opts)
    f2 = two.gather_fields(names)
    migrated = COMM.allreduce(two.migrated)
    worst = 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(names)
        for k in ("id", *names):
            a, b = f1[k].astype(float), f2[k].astype(float)
            worst = max(worst, np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))
    worst = COMM.bcast(worst)
    PETSc.Sys.Print(f"\n3D {shape}: max relative difference {worst:.2e}, {migrated} migrations")
    assert all_true(worst <= 1e-12 and migrated > 0), (worst, migrated)


def _node_positions(grid, idx):
    """Coordinates (n, nn, 3) of the ghosted-local node indices ``idx``."""
    gs, gz = grid.ghost_start, grid.ghost_size
    ijk = np.stack([idx % gz[0], (idx // gz[0]) % gz[1], idx // (gz[0] * gz[1])], axis=-1)
    return grid.lo + grid.h * (ijk + gs)


@pytest.mark.parametrize("shape", SHAPES_3D)
def test_3d_shapes_reproduce_constants_and_linear_fields_next_to_rank_boundaries(shape):
    # Claim: every 3D shape has partition of unity, zero gradient sum and reproduces linear
    # fields (sum_i N_i x_i = x_p, sum_i x_i (x) grad N_i = I; the B-splines' and uGIMP's
    # face treatment keeps both), on every rank, with its ghosted-local node indices
    # inside the rank's ghosted block: round-off only (1e-12).  A = 0.1 moves the
    # particles off the lattice; the particles in the cells next to the rank boundary
    # (z = 1/2 on 2 ranks) are checked by the same sums (asserted present).
    sim = make_sim({**BASE, "mms_amplitude": 0.1, "mpm_h": 1 / 8, "mpm_shape": shape})
    evaluate_shapes(sim)
    n, grid, c = sim.particles.local_size, sim.grid, sim.cache
    w, gw, idx = c.w[:n], c.gw[:n], c.idx[:n]
    with sim.particles.access("x") as x:
        xp = np.array(x)
    xi = _node_positions(grid, idx)
    unity = np.abs(w.sum(axis=1) - 1.0).max()
    grad = np.abs(gw.sum(axis=1)).max() * grid.h
    linear = np.abs(np.einsum("pk,pkd->pd", w, xi) - xp).max() / grid.h
    ident = np.abs(np.einsum("pka,pkb->pab", xi, gw) - np.eye(3)).max()
    inside = idx.min() >= 0 and idx.max() < int(np.prod(grid.ghost_size))
    near = COMM.allreduce(int(np.sum(np.abs(xp[:, 2] - 0.5) < grid.h)))
    worst = COMM.allreduce(max(unity, grad, linear, ident), op=MAX)
    PETSc.Sys.Print(f"\n3D {shape}: worst {worst:.2e}, {near} particles next to z = 1/2")
    assert all_true(worst <= 1e-12 and inside and near > 0), (unity, grad, linear, ident)


def test_3d_output_is_read_by_meshio_as_hexahedra():
    # Claim: the grid of a 3D run is written as hexahedra (8 nodes a cell, VTK order) and
    # its particles as vectors of 3 and tensors of 9: meshio reads both series.
    import meshio

    base = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-3d-") if COMM.rank == 0 else None)
    stem = os.path.join(base, "vib")
    sim = run_case({**BASE, "mpm_h": 1 / 4, "mpm_output": stem, "mpm_output_interval": 10})
    total = sim.particles.global_size  # collective
    ok = True
    if COMM.rank == 0:
        with meshio.xdmf.TimeSeriesReader(stem + "_grid.xdmf") as r:
            pts, cells = r.read_points_cells()
            _, grid_data, _ = r.read_data(r.num_steps - 1)
        with meshio.xdmf.TimeSeriesReader(stem + ".xdmf") as r:
            r.read_points_cells()  # the reader's mesh first (meshio needs it)
            _, part_data, _ = r.read_data(r.num_steps - 1)
        hexa = cells[0]
        lower = pts[hexa.data[0]]
        ok = (hexa.type == "hexahedron" and hexa.data.shape == (64, 8) and pts.shape == (125, 3)
              and np.allclose(lower.min(0), 0.0) and np.allclose(lower.max(0), 0.25)
              and grid_data["velocity"].shape == (125, 3)
              and part_data["stress"].shape == (total, 9))
    assert all_true(COMM.bcast(ok))


@pytest.mark.parametrize("extra,expect", [
    (["-mpm_shape", "cpdi2"], "option -mpm_shape: value 'cpdi2' is not allowed with -mpm_dim 3;"
     " shapes in 3D: bspline2|bspline3|linear|ugimp"),
    (["-mpm_material", "tresca"], "option -mpm_material: value 'tresca' is not allowed with "
     "-mpm_dim 3; materials in 3D: linear_elastic|neo_hookean"),
    (["-mpm_antilocking", "cell"], "option -mpm_antilocking: value 'cell' is not allowed with "
     "-mpm_dim 3; 3D supports none"),
    (["-mpm_bc_zmin", "friction:0.3"], "option -mpm_bc_zmin: value 'friction:0.3' is not "
     "allowed with -mpm_dim 3"),
])
def test_3d_refuses_what_it_does_not_support_in_one_line(extra, expect):
    # Claim: a feature without a 3D kernel is refused before any particle exists, in one
    # line naming the option, the value and what 3D offers.
    rc, out, err = run_child([PYTHON, "-m", "petscmpm", "-options_file",
                              "options/mms_vibration_3d.opts", "-mpm_monitor", "0", *extra])
    lines = [ln for ln in (out + err).splitlines() if "error" in ln.lower()]
    assert all_true(rc == 1 and len(lines) == 1 and expect in lines[0]), (rc, out, err)


