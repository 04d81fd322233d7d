"""Strip footings (petscmpm/footing.py) and surface loads (petscmpm/loads.py)."""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
from mpmtest import COMM, all_true, newton_rates, read_opts_file, run_case

from petscmpm.errors import UserError


def _tmp():
    d = tempfile.mkdtemp(prefix="petscmpm-footing-") if COMM.rank == 0 else None
    return COMM.bcast(d, root=0)


def _opts(name, **over):
    o = read_opts_file(name)
    d = _tmp()
    o.update({"footing_curve_file": os.path.join(d, "curve.csv"),
              "mpm_summary": os.path.join(d, "summary.json")})
    o.pop("mpm_output", None)
    o.pop("mpm_output_interval", None)
    o.update(over)
    return o


def test_tresca_footing_matches_prandtl_within_five_percent():
    # Claim: the smooth strip footing on weightless Tresca clay (options/footing_tresca.opts:
    # explicit, CPDI1, node anti-locking, h = B/15) carries the mean pressure (2 + pi) s_u
    # over settlement/B in [0.10, 0.15] within 5 %.  Measured +4.63 % on 1 and 2 ranks (the
    # discretisation error: +0.20 % at h = B/21, -2.39 % at h = B/31, docs/footing.md).
    sim = run_case(_opts("footing_tresca.opts"))
    f = sim.summary["footing"]
    assert all_true(abs(f["analytic_pressure"] - (2 + math.pi) * 1e4) < 1e-9)
    assert all_true(abs(f["ratio"] - 1) < 0.05), f["ratio"]
    # the curve file holds every step; its plateau mean is the summary's
    if COMM.rank == 0:
        c = np.loadtxt(f"{sim.case.curve_file}", delimiter=",", skiprows=1)
        inside = (c[:, 2] >= 0.10) & (c[:, 2] <= 0.15)
        assert abs(c[inside, 3].mean() - f["limit_pressure"]) < 1e-9 * f["limit_pressure"]


def test_associated_mohr_coulomb_footing_within_ten_percent_of_prandtl_reissner():
    # Claim: c = 5 kPa, phi = psi = 30 deg, weightless (options/footing_mc.opts: explicit,
    # CPDI1, one particle per cell, h = B/15): the limit pressure is within 10 % of
    # c N_c = 30.14 c = 150.7 kPa.  Measured 136.2 kPa (-9.6 %; the curve peaks at +5 % near
    # settlement/B = 0.05 and drifts down, docs/footing.md), so the margin is small but the
    # run is deterministic and rank-independent.
    sim = run_case(_opts("footing_mc.opts"))
    f = sim.summary["footing"]
    phi = math.radians(30)
    nq = math.exp(math.pi * math.tan(phi)) * math.tan(math.pi / 4 + phi / 2) ** 2
    assert all_true(abs(f["analytic_pressure"] - 5e3 * (nq - 1) / math.tan(phi)) < 1e-6)
    assert all_true(abs(f["analytic_pressure"] - 150.7e3) < 0.05e3)
    assert all_true(abs(f["ratio"] - 1) < 0.10), f["ratio"]


def test_newton_converges_quadratically_on_a_mohr_coulomb_footing_step():
    # Claim: implicit total-Lagrangian footing steps on associated Mohr-Coulomb (h = B/7,
    # 6 steps to settlement/B = 0.03, LU through PCREDUNDANT) converge quadratically: the
    # rate p = log(r_{k+1}/r_k) / log(r_k/r_{k-1}) of the last iterations above the
    # round-off floor (1e-12 r_0) is >= 1.8 on the plastic steps that need >= 6 iterations
    # (measured 1.99 on the last).
    o = _opts("footing_mc.opts", mpm_h=1 / 7, mpm_ppc=2, mpm_stepper="implicit",
              mpm_implicit_frame="total", mpm_final_time=0.6, mpm_load_steps=6,
              ksp_type="gmres", pc_type="redundant", redundant_pc_type="lu",
              snes_rtol=1e-12, snes_atol=1e-8, snes_max_it=25)
    o.pop("mpm_damping")
    sim = run_case(o)
    rates = newton_rates(sim.stepper.history, 6)
    with sim.particles.access("plastic_shear_strain") as xi:
        plastic = sum(COMM.allgather(int((xi > 0).sum())))
    q = sim.summary["footing"]["pressure_curve"][-1][1]
    assert all_true(plastic > 0 and q > 0.9 * 150.7e3), (plastic, q)
    assert all_true(len(rates) >= 1 and rates[-1] >= 1.8), rates


def test_mohr_coulomb_footing_is_rank_independent():
    # Claim: the explicit Mohr-Coulomb footing with plastic points on both ranks gives the
    # same pressure curve on 1 rank as on 2, to round-off (1e-12 of the pressure).
    import json

    from mpmtest import PYTHON, run_child

    o = _opts("footing_mc.opts", mpm_final_time=0.4)
    two = run_case(o)
    with two.particles.access("plastic_shear_strain", "x") as (xi, x):
        xs = x[xi[:, 0] > 0, 0]
    spans = COMM.allgather((float(xs.min()), float(xs.max())) if xs.size else None)
    js = os.path.join(_tmp(), "one.json")
    args = [PYTHON, "-m", "petscmpm"] + [w for k, v in o.items() for w in (f"-{k}", str(v))]
    rc, out, err = run_child(args + ["-mpm_summary", js])
    one = json.load(open(js)) if COMM.rank == 0 and rc == 0 else None
    one = COMM.bcast(one, root=0)
    a = np.array(two.summary["footing"]["pressure_curve"])
    assert all_true(rc == 0 and all(s is not None for s in spans)), (rc, err, spans)
    b = np.array(one["footing"]["pressure_curve"])
    assert all_true(a.shape == b.shape and np.all(np.abs(a - b) <= 1e-12 * np.abs(a).max()))


def test_footing_width_must_fit_the_grid():
    # Claim: a footing whose half width is not (k + 1/2) h is a one-line error naming
    # -footing_width, -mpm_h and grid spacings that fit.
    o = _opts("footing_tresca.opts", mpm_h=0.0625, mpm_final_time=0.01)
    try:
        run_case(o)
        msg = ""
    except UserError as e:
        msg = str(e)
    assert all_true("-footing_width" in msg and "-mpm_h 0.0625" in msg and "integer + 1/2"
                    in msg and "\n" not in msg), msg


def test_surface_load_nodal_forces_add_up_to_the_traction():
    # Claim: the nodal forces of a surface load on [0, 0.25] m (petscmpm/loads.py) add up
    # to t (x1 - x0) exactly (1e-12), and the suddenly loaded elastic soil of
    # options/mc_loading.opts balances energy: kinetic + strain = external work within
    # 2 % (FLIP's dissipation at the load's sudden start; measured 1.5 %).
    o = read_opts_file("mc_loading.opts")
    o.pop("mpm_output")
    o.pop("mpm_output_interval")
    o.pop("mpm_output_fields")
    sim = run_case(o)
    f = COMM.allreduce(sim.assembly.nodal_load.sum(axis=0))
    assert all_true(abs(f[0]) < 1e-12 and abs(f[1] + 1e3 * 0.25) < 1e-12 * 250), f
    e = sim.summary["energy"]
    assert all_true(abs(e["kinetic"] + e["strain"] - e["external_work"])
                    < 0.02 * e["external_work"]), e
