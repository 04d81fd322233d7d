"""Quasi-static accuracy of the self-weight column at large strain (issue 18).  mpiexec -n 2."""

from __future__ import annotations

import numpy as np
from mpmtest import all_true, fitted_rate, read_opts_file, run_case

HS = (0.125, 0.0625, 0.03125, 0.015625)


def _errors(opts, shape, h, **extra):
    o = {**read_opts_file(opts), "mpm_shape": shape, "mpm_h": h, **extra}
    return run_case(o).summary["errors"]


def test_large_strain_column_converges_with_cpgimp_and_cpdi1():
    # Claim (issue 18): at 25 % compression (options/column_large_strain.opts: 4 load
    # steps, total-Lagrangian frame) cpGIMP and CPDI1 converge over three refinements:
    # particle stress at rate 1 (measured 2.713e-2, 1.357e-2, 6.783e-3, 3.392e-3: the cell-
    # constant stress of linear-hat shapes, alternating +-rho g h/4, halves exactly with h;
    # 0.99 allows the round-off of that exact halving), recovered (double-mapped) stress at
    # >= 1.8 (measured 2.0) and displacement at >= 1.5 (measured 2.0).  In the updated frame
    # the particle stress of the same runs goes 2.3e-3, 2.7e-3, 1.0e-3 (CPDI1, h = 1/16..
    # 1/64): the floor (docs/implicit.md).
    rates = {}
    for shape in ("cpgimp", "cpdi1"):
        errs = [_errors("column_large_strain.opts", shape, h) for h in HS]
        rates[shape] = (fitted_rate(HS, [e["stress_normalised"] for e in errs]),
                        fitted_rate(HS, [e["stress_recovered_normalised"] for e in errs]),
                        fitted_rate(HS, [e["displacement_rms"] for e in errs]),
                        errs[-1]["max_vertical_compression"])
    ok = all(r[0] >= 0.99 and r[1] >= 1.8 and r[2] >= 1.5 and r[3] > 0.24
             for r in rates.values())
    assert all_true(ok), rates


def test_small_strain_column_ugimp_keeps_its_rate_over_the_last_refinement():
    # Claim: at the default 6.8 % (options/column_self_weight.opts, uGIMP, 4 load steps) in
    # the total frame the particle stress keeps rate 1 from h = 1/32 to 1/64 (7.535e-3 ->
    # 3.768e-3; the updated frame gives 2.14e-3 -> 1.45e-3, rate 0.56, because uGIMP's
    # undeformed domains overlap once the particles have moved) and the recovered stress
    # rate 2 (5.21e-4 -> 1.33e-4).
    hs = HS[2:]
    errs = [_errors("column_self_weight.opts", "ugimp", h, mpm_implicit_frame="total")
            for h in hs]
    raw = [e["stress_normalised"] for e in errs]
    rec = [e["stress_recovered_normalised"] for e in errs]
    r_raw = np.log(raw[0] / raw[1]) / np.log(2.0)
    r_rec = np.log(rec[0] / rec[1]) / np.log(2.0)
    assert all_true(r_raw > 0.99 and r_rec > 1.8), (raw, rec)


def test_total_frame_does_not_depend_on_the_load_steps():
    # Claim: the neo-Hookean column is path independent, and so is its total-Lagrangian
    # discretisation: 1 and 4 load steps end at the same solution to the Newton tolerance
    # (snes_rtol 1e-10: 1e-9 of the stress error itself).
    one = _errors("column_large_strain.opts", "cpdi1", 0.0625, mpm_load_steps=1)
    four = _errors("column_large_strain.opts", "cpdi1", 0.0625)
    ok = all(abs(one[k] - four[k]) <= 1e-9 * abs(four[k]) + 1e-14 for k in four)
    assert all_true(ok), (one, four)


def test_recovered_stress_and_total_frame_are_rank_independent():
    # Claim: the total frame and the recovery (a P2G and a G2P) give the same errors on 1
    # rank as on 2, to 1e-12 relative.
    import json
    import os
    import tempfile

    from mpmtest import COMM, PYTHON, run_child

    # the solves to round-off: a 1e-10 Newton tolerance with preconditioners that differ
    # between 1 and 2 ranks leaves 4e-12 in the recovered stress error
    tight = {"mpm_load_steps": 2, "snes_rtol": 1e-14, "snes_atol": 1e-12, "ksp_rtol": 1e-14}
    two = _errors("column_large_strain.opts", "cpdi1", 0.0625, **tight)
    d = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None, root=0)
    js = os.path.join(d, "one.json")
    rc, out, err = run_child([PYTHON, "-m", "petscmpm", "-options_file",
                              "options/column_large_strain.opts", "-mpm_shape", "cpdi1",
                              "-mpm_h", "0.0625", "-mpm_summary", js,
                              *[w for k, v in tight.items() for w in (f"-{k}", str(v))]])
    one = None
    if COMM.rank == 0 and rc == 0:
        with open(js) as fh:
            one = json.load(fh)["errors"]
    one = COMM.bcast(one, root=0)
    ok = rc == 0 and all(abs(one[k] - two[k]) <= 1e-12 * abs(two[k]) for k in two)
    assert all_true(ok), (one, two, err[-800:])


def test_total_frame_refuses_dynamics_and_moving_corners():
    from petscmpm.errors import UserError

    msgs = []
    for extra in ({"mpm_implicit_mode": "newmark", "mpm_dt": 1e-3}, {"mpm_shape": "cpdi2"}):
        try:
            _errors("column_large_strain.opts", "cpdi1", 0.125, **extra)
            msgs.append("")
        except UserError as exc:
            msgs.append(str(exc))
    ok = "with -mpm_implicit_mode newmark" in msgs[0] and "with -mpm_shape cpdi2" in msgs[1]
    assert all_true(ok), msgs
