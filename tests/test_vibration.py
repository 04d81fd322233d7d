"""Axis-aligned vibration MMS (seed §5.4.1): convergence rates and rank independence."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true, fitted_rate, read_opts_file, run_case
from petsc4py import PETSc

BASE_1D = read_opts_file("mms_vibration_1d.opts")
BASE_1D.pop("mpm_monitor", None)


@pytest.mark.parametrize("shape", ["linear", "ugimp"])
def test_vibration_1d_small_amplitude_displacement_rate_at_least_1_8(shape):
    # Claim (issue 2; seed Fig. 80): with A = 1e-4 no particle crosses a cell, and both
    # linear MPM and uGIMP converge at second order in displacement.  1.8 leaves room for
    # the pre-asymptotic coarsest grid (h = 1/8), as in Steffen et al. (2008).
    hs = [1 / 8, 1 / 16, 1 / 32, 1 / 64, 1 / 128]
    errs = []
    for h in hs:
        sim = run_case({**BASE_1D, "mpm_h": h, "mpm_shape": shape})
        errs.append(sim.summary["errors"]["displacement_rms"])
    rate = fitted_rate(hs, errs)
    PETSc.Sys.Print(f"\n{shape}: errors {errs}, fitted displacement rate {rate:.3f}")
    assert all_true(rate >= 1.8), (shape, rate, errs)


def _fields(sim):
    return sim.gather_fields(["x", "v", "stress", "F"])


@pytest.mark.parametrize("dim,shape", [(1, "linear"), (2, "ugimp"), (2, "linear"),
                                       (2, "cpgimp"), (2, "cpgimp_stretch"), (2, "cpdi1"),
                                       (2, "bspline2"), (1, "bspline3"), (2, "cpdi2"),
                                       (2, "ddmp")])
def test_one_and_two_ranks_give_the_same_particle_fields(dim, shape):
    # Claim: the decomposition changes only the order of floating-point sums, so the particle
    # fields agree to 1e-12 relative (observed ~1e-14).  A = 0.1 makes particles cross the
    # rank boundary (checked: migrations > 0).
    opts = read_opts_file(f"mms_vibration_{dim}d.opts")
    opts.pop("mpm_monitor", None)
    opts.update({"mms_amplitude": 0.1, "mpm_h": 1 / 32 if dim == 1 else 1 / 16,
                 "mpm_shape": shape, "mpm_final_time": 0.01})
    two = run_case(opts)
    f2 = _fields(two)
    migrated = COMM.allreduce(two.migrated)
    one = run_case(opts, comm=PETSc.COMM_SELF) if COMM.rank == 0 else None
    ok = True
    worst = 0.0
    if COMM.rank == 0:
        f1 = _fields(one)
        for k in ("id", "x", "v", "stress", "F"):
            a, b = f1[k].astype(float), f2[k].astype(float)
            scale = max(np.abs(a).max(), 1e-300)
            rel = np.abs(a - b).max() / scale
            worst = max(worst, rel)
            ok &= rel <= 1e-12
    worst = COMM.bcast(worst)
    PETSc.Sys.Print(f"\ndim {dim} {shape}: max relative difference {worst:.2e}, "
                    f"{migrated} migrations")
    assert all_true(ok and migrated > 0), (worst, migrated)


def test_convected_domains_converge_at_large_amplitude_where_ugimp_does_not():
    # Claim (seed §2.2.3, Fig. 81; Wallstedt & Guilkey 2008): with A = 0.1 the material
    # stretches by up to 1.63; uGIMP's fixed domains open gaps and its displacement error
    # grows under refinement (1/32 -> 1/128: 8.8e-4 -> 3.3e-3), cpGIMP's domains follow F and
    # its error falls at nearly second order (2.6e-4 -> 2.0e-5; asserted rate >= 1.5), and
    # so does CPDI1's (2.6e-4 -> 2.2e-5).
    errs = {}
    for shape in ("ugimp", "cpgimp", "cpdi1"):
        errs[shape] = [run_case({**BASE_1D, "mms_amplitude": 0.1, "mpm_h": h,
                                 "mpm_shape": shape}).summary["errors"]["displacement_rms"]
                       for h in (1 / 32, 1 / 64, 1 / 128)]
    rate_cp = fitted_rate([1 / 32, 1 / 64, 1 / 128], errs["cpgimp"])
    rate_cpdi = fitted_rate([1 / 32, 1 / 64, 1 / 128], errs["cpdi1"])
    PETSc.Sys.Print(f"\nA = 0.1: {errs}, cpGIMP rate {rate_cp:.2f}, CPDI1 {rate_cpdi:.2f}")
    assert all_true(rate_cp >= 1.5 and rate_cpdi >= 1.5 and errs["ugimp"][-1] > errs["ugimp"][0])


def test_quadratic_bspline_at_large_amplitude_is_limited_by_the_particle_quadrature():
    # Claim (issue 3; Steffen, Kirby & Berzins 2008 report a rate of about 2): at A = 0.1
    # quadratic B-splines converge only with enough quadrature points.  With 2 points per
    # cell the displacement error grows under refinement (measured 4.5e-4 at h = 1/32 to
    # 1.6e-3 at 1/128), where the stretched bar (1.63) leaves 0.82 h between points for the
    # wide, smooth B-spline gradients; with 8 it falls at rate >= 1.5 (measured 3.48e-4,
    # 1.06e-4, 3.52e-5: 1.65).  Not the time step (0.1 h/c instead of 0.4: 3.52e-4,
    # 1.09e-4, 3.02e-5) and not the boundary (A = 1e-4 gives h^3.9 up to the walls).  The
    # remaining shortfall from 2 comes with the lumped projection (docs/cases.md).
    hs = (1 / 32, 1 / 64, 1 / 128)
    errs = {ppc: [run_case({**BASE_1D, "mms_amplitude": 0.1, "mpm_h": h, "mpm_ppc": ppc,
                            "mpm_shape": "bspline2"}).summary["errors"]["displacement_rms"]
                  for h in hs] for ppc in (2, 8)}
    rate8 = fitted_rate(list(hs), errs[8])
    PETSc.Sys.Print(f"\nbspline2, A = 0.1: {errs}, rate at 8 ppc {rate8:.2f}")
    assert all_true(errs[2][-1] > errs[2][0] and rate8 >= 1.5)
