"""Implicit Newton-Krylov stepper (issue 5): the confined column under self-weight."""

from __future__ import annotations

import numpy as np
from mpmtest import COMM, all_true, fitted_rate, read_opts_file, run_case
from petsc4py import PETSc

COLUMN = read_opts_file("column_self_weight.opts")
TIGHT = {"ksp_rtol": 1e-13, "snes_rtol": 1e-12, "snes_atol": 1e-10}


def test_assembled_tangent_gives_quadratic_newton_on_the_large_deformation_column():
    # Claim: the tangent is the exact derivative of the residual, so with (nearly) exact
    # linear solves Newton converges quadratically: ln(r_{k+1}/r_0) / ln(r_k/r_0) -> 2.
    # E = 25 kPa compresses the base by > 20 % (measured 23.5 %); the last ratio before the
    # round-off floor (r/r_0 ~ 1e-14) is asserted >= 1.8 (measured 2.45).
    sim = run_case({**COLUMN, **TIGHT, "column_E": 2.5e4})
    comp = sim.summary["errors"]["max_vertical_compression"]
    r = np.array(sim.stepper.history[-1]["residuals"])
    rel = r / r[0]
    usable = rel[(rel < 1) & (rel > 1e-12)]
    ratios = np.log(usable[1:]) / np.log(usable[:-1])
    PETSc.Sys.Print(f"\nbase compression {comp:.3f}, relative residuals {rel}, "
                    f"log ratios {ratios}")
    assert all_true(comp > 0.2 and len(ratios) >= 1 and ratios[-1] >= 1.8)


def test_matrix_free_and_assembled_jacobians_give_the_same_solution():
    # Claim: -snes_mf (finite-difference Jacobian-vector products, no preconditioner) and
    # the assembled tangent solve the same nonlinear system: same column error to the
    # solver tolerance (1e-8 relative).  The MF linear solves ask only 1e-8: differencing
    # noise (~1e-8) breaks GMRES down below that.
    a = run_case({**COLUMN, **TIGHT}).summary["errors"]["stress_normalised"]
    m = run_case({**COLUMN, "snes_mf": "", "ksp_type": "gmres", "pc_type": "none",
                  "ksp_rtol": 1e-8}).summary["errors"]["stress_normalised"]
    mo = run_case({**COLUMN, "snes_mf_operator": "", "ksp_type": "gmres", "pc_type": "gamg",
                   "ksp_rtol": 1e-8}).summary["errors"]["stress_normalised"]
    assert all_true(abs(a - m) < 1e-8 * a and abs(a - mo) < 1e-8 * a), (a, m, mo)


def test_column_error_decreases_under_refinement_for_ugimp():
    # Claim: uGIMP's column stress error converges (fitted rate >= 0.9 over 4 grids;
    # measured 1.3); linear MPM's does not (cell-crossing stress jumps; docs/implicit.md).
    hs = [0.125, 0.0625, 0.03125, 0.015625]
    errs = [run_case({**COLUMN, "mpm_h": h}).summary["errors"]["stress_normalised"] for h in hs]
    rate = fitted_rate(hs, errs)
    PETSc.Sys.Print(f"\nuGIMP column errors {errs}, rate {rate:.2f}")
    assert all_true(rate >= 0.9)


def test_implicit_column_is_the_same_on_1_and_2_ranks():
    # Claim: 1 and 2 ranks agree to the solver tolerance (1e-9 relative in the stress).
    opts = {**COLUMN, **TIGHT, "ksp_type": "cg", "pc_type": "jacobi"}
    two = run_case(opts)
    f2 = two.gather_fields(["x", "stress"])
    worst = 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(["x", "stress"])
        worst = max(np.abs(f1[k] - f2[k]).max() / np.abs(f1[k]).max() for k in ("x", "stress"))
    worst = COMM.bcast(worst)
    assert all_true(worst < 1e-9), worst


def _vibration(extra):
    opts = read_opts_file("mms_vibration_1d.opts")
    for k in ("mpm_monitor", "mpm_cfl", "mpm_cfl_velocity"):
        opts.pop(k)
    return run_case({**opts, "mpm_h": 1 / 16, **extra}).summary


def test_implicit_dynamic_steppers_on_the_vibration_mms():
    # Claims (1D vibration, A = 1e-4, h = 1/16, c = 100 m/s):
    # * at the explicit dt = 0.4 h/c (explicit error 2.15e-7), implicit generalized-alpha
    #   (rho_inf = 0.8) is within 2x of it (measured 3.0e-7) and Newmark within 2.5x (4.2e-7);
    # * issue 5: with 10x the step of an explicit run at the seed's dt = 0.05 h/c (error
    #   2.47e-7), i.e. dt = 0.5 h/c, both implicit steppers are within 2x of that explicit
    #   error (measured 3.23e-7 = 1.30x and 4.38e-7 = 1.77x).  Against the explicit run at
    #   0.4 h/c, 10x the step (4 h/c) is 13-23x worse: the time error of a second-order
    #   scheme at omega dt = 0.79 then dominates (docs/implicit.md).
    base = {"mpm_stepper": "implicit", "ksp_rtol": 1e-12, "pc_type": "jacobi"}
    hc = (1 / 16) / 100
    vib = {**read_opts_file("mms_vibration_1d.opts"), "mpm_h": 1 / 16, "mpm_monitor": 0}
    ex = run_case(vib).summary["errors"]["displacement_rms"]
    vib.pop("mpm_cfl")
    vib.pop("mpm_cfl_velocity")
    small = run_case({**vib, "mpm_dt": 0.05 * hc}).summary
    ex_small = small["errors"]["displacement_rms"]
    ga1 = _vibration({**base, "mpm_implicit_mode": "genalpha", "mpm_dt": 0.4 * hc})
    nm1 = _vibration({**base, "mpm_implicit_mode": "newmark", "mpm_dt": 0.4 * hc})
    ga10 = _vibration({**base, "mpm_implicit_mode": "genalpha", "mpm_dt": 0.5 * hc})
    nm10 = _vibration({**base, "mpm_implicit_mode": "newmark", "mpm_dt": 0.5 * hc})
    e = {k: s["errors"]["displacement_rms"] for k, s in
         {"ga1": ga1, "nm1": nm1, "ga10": ga10, "nm10": nm10}.items()}
    PETSc.Sys.Print(f"\nexplicit 0.4 h/c {ex:.3e}, 0.05 h/c {ex_small:.3e}; implicit {e}")
    assert all_true(e["ga1"] < 2 * ex and e["nm1"] < 2.5 * ex and e["ga10"] < 2 * ex_small
                    and e["nm10"] < 2 * ex_small and small["steps"] == 10 * ga10["steps"])
