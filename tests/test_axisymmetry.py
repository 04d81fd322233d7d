"""Axisymmetric formulation (petscmpm/axisymmetry.py): Lamé's cylinder, uniaxial
compression of a solid cylinder, totals, rank independence and refused combinations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpmtest import COMM, all_true, fitted_rate, make_sim, rank_difference, read_opts_file, run_case
from petsc4py import PETSc

from petscmpm.errors import UserError


def _lame(h, **extra):
    opts = {**read_opts_file("lame_cylinder.opts"), "mpm_h": h, "lame_pressure": 1.0, **extra}
    opts.pop("mpm_summary")
    return opts


def test_lame_cylinder_stress_converges_at_first_order_with_ugimp():
    # Claim: the thick-walled cylinder (a = 0.5, b = 1, plane strain in z) under internal
    # pressure matches Lamé's sigma_rr and sigma_tt with an RMS error that falls at
    # first order in h.  Measured (1 kPa -> 1 Pa to keep geometric nonlinearity at 1e-6):
    # 0.0588, 0.0296, 0.0148 at h = 1/16, 1/32, 1/64 (rate 1.0); the rest of the error is
    # the particles next to the loaded and free faces (one layer of O(1) error in sigma_rr
    # would give rate 1/2).  Bounds: rate >= 0.9 and 2 % at 1/64; the displacement RMS
    # 1.5e-4 .. 7e-4 (what the damping leaves of the ringing after 1 s) below 2e-3.
    hs = [1 / 16, 1 / 32, 1 / 64]
    errs, disp = [], []
    for h in hs:
        e = run_case(_lame(h)).summary["errors"]
        errs.append(e["stress_rms_rel"])
        disp.append(e["displacement_rms_rel"])
    rate = fitted_rate(hs, errs)
    PETSc.Sys.Print(f"\nLamé: stress RMS {errs}, rate {rate:.3f}; displacement RMS {disp}")
    assert all_true(rate >= 0.9 and errs[-1] < 0.02 and max(disp) < 2e-3)


@pytest.mark.parametrize("shape", ["linear", "ugimp", "bspline2", "cpdi1"])
def test_uniaxial_compression_of_a_solid_cylinder_has_the_exact_radial_expansion(shape):
    # Claim: a solid elastic cylinder (R = 0.5, H = 1, E = 1 MPa, nu = 0.3) compressed
    # axially through its top at 1 mm/s on a smooth base expands radially as
    # u_r = nu eps r at every particle, including those next to the axis (no division
    # by zero there, v_r = 0 on it).  Measured after 1 s (eps = 1e-3): max |u_r - exact| /
    # (nu eps R) 0.27 % (linear) .. 0.56 % (bspline2), the residual inertia of the start
    # (|sigma_rr| <= 9 Pa against sigma_zz = -1 kPa); sigma_zz = -E eps within 0.01 %.
    # Bounds 1.5 % and 0.1 %.
    opts = {**read_opts_file("axisymmetric_compression.opts"), "mpm_shape": shape}
    opts.pop("mpm_summary")
    sim = run_case(opts)
    eps = 1e-3 * sim.time / 1.0
    with sim.particles.access("x", "r0", "stress") as (x, r0, s):
        err = np.abs((x[:, 0] - r0[:, 0]) - 0.3 * eps * r0[:, 0]).max(initial=0.0)
        szz = s[:, 3].sum()
    err = COMM.allreduce(err, op=_max()) / (0.3 * eps * 0.5)
    n = sim.particles.global_size
    szz = COMM.allreduce(szz) / n
    PETSc.Sys.Print(f"\n{shape}: radial expansion error {err:.3e}, sigma_zz {szz:.3f} Pa")
    assert all_true(err < 0.015 and abs(szz + 1e3) < 1.0)


def test_tresca_cylinder_yields_at_twice_the_strength_in_uniaxial_compression():
    # Claim: with the hoop stress in the Tresca return (principal return, phi = 0), a
    # cylinder compressed axially yields at sigma_zz = -2 s_u, sigma_rr = sigma_tt = 0
    # (the 3D Tresca surface; the plane-strain in-plane surface would not see sigma_tt).
    # s_u = 100 Pa, nu = 0.45, cell anti-locking; measured mean sigma_zz -199.7 Pa
    # (range -204 .. -195: the dynamics of the start).  Bound 2 %.
    opts = {**read_opts_file("axisymmetric_compression.opts"), "body_rod_material": "tresca",
            "body_rod_tresca_su": 100.0, "body_rod_nu": 0.45, "mpm_antilocking": "cell"}
    opts.pop("mpm_summary")
    sim = run_case(opts)
    with sim.particles.access("stress") as s:
        szz = COMM.allreduce(s[:, 3].sum()) / sim.particles.global_size
    assert all_true(abs(szz + 200.0) < 4.0), szz


def test_totals_are_two_pi_times_the_per_radian_sums():
    # Claim: a solid cylinder (R = 0.5, H = 1, rho = 1000) moving at 1 m/s along z has
    # the total kinetic energy rho pi R^2 H / 2 = 392.70 J and momentum rho pi R^2 H =
    # 785.40 kg m/s: the per-radian masses m_p = rho R_p A_p sum to rho R^2 H / 2 exactly
    # for lattice particles (midpoint rule on r dr is exact for a linear integrand), so
    # to round-off.
    opts = {**read_opts_file("axisymmetric_compression.opts"), "body_rod_velocity": "0,1",
            "mpm_final_time": 1e-6, "mpm_max_steps": 1}
    for k in ("scene_bc_top_region", "scene_bc_top_kind", "mpm_summary"):
        opts.pop(k)
    opts["mpm_bc_ymin"] = "free"
    sim = make_sim(opts)
    e, p = sim.energies(), sim.momenta()
    ke, mom = 1000 * math.pi * 0.25 / 2, 1000 * math.pi * 0.25
    assert all_true(abs(e["kinetic"] - ke) < 1e-9 * ke and abs(p["linear"][1] - mom) < 1e-9 * mom)


def test_axisymmetric_runs_agree_on_one_and_two_ranks():
    # Claim: the Lamé cylinder at h = 1/16 gives the same particles on 1 and 2 ranks to
    # 1e-12 (relative): the hoop terms are per particle.  Viscous damping here: Cundall's
    # local damping takes sign(v) of nodes at rest, where round-off decides (measured
    # 3e-7 with it, 3e-15 without).
    opts = {**_lame(1 / 16), "mpm_final_time": 0.2, "mpm_local_damping": 0.0,
            "mpm_damping": 20.0}
    worst = rank_difference(opts, ["x", "stress", "stress_zz"])
    assert all_true(worst < 1e-12), worst


@pytest.mark.parametrize("extra,needle", [
    ({"scene_domain": "-0.25,0,0.75,1"}, "the radius must be >= 0"),
    ({"mpm_bc_xmin": "free"}, "-mpm_bc_xmin: value 'free' is not allowed"),
    ({"body_rod_material": "neo_hookean"}, "-mpm_material: value 'neo_hookean'"),
    ({"mpm_stepper": "implicit"}, "-mpm_stepper: value 'implicit' is not allowed"),
    ({"mpm_shape": "ddmp"}, "-mpm_shape: value 'ddmp' is not allowed"),
    ({"mpm_filter": "nullspace"}, "-mpm_filter: value 'nullspace' is not allowed"),
])
def test_unsupported_axisymmetric_combinations_are_one_line_errors(extra, needle):
    opts = {**read_opts_file("axisymmetric_compression.opts"), **extra}
    opts.pop("mpm_summary")
    with pytest.raises(UserError) as err:
        make_sim(opts)
    msg = str(err.value)
    assert needle in msg and "\n" not in msg, msg


def _max():
    from mpi4py import MPI

    return MPI.MAX
