"""Mohr-Coulomb (issue 13): element tests through the material-point driver, the consistent
tangent against finite differences, an MPM run on 1 and 2 ranks, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpmtest import all_true, options

MC = {"mpm_material": "mohr_coulomb", "mpm_E": 1e7, "mpm_nu": 0.3, "mpm_mc_c": 5e3,
      "mpm_mc_phi": 30, "mpm_mc_psi": 0}


def _element(**extra):
    from petsc4py import PETSc

    from petscmpm.element import run_element
    from petscmpm.options import OptionReader

    with options({**MC, **extra}) as db:
        return run_element(OptionReader(db), comm=PETSc.COMM_SELF)


@pytest.mark.parametrize("phi,c,s3", [(30, 5e3, 100e3), (20, 10e3, 50e3), (35, 0.0, 200e3)])
def test_triaxial_compression_fails_on_the_mohr_coulomb_line(phi, c, s3):
    # Claim: plane-strain triaxial (biaxial) compression at confining sigma_3 reaches
    # sigma_1 = sigma_3 N_phi + 2 c sqrt(N_phi), N_phi = (1 + sin phi)/(1 - sin phi)
    # (compression positive), to 1e-10 relative: the return is exact and sigma_xx is held
    # at sigma_3 by Newton to 1e-12.
    h = _element(mpm_mc_phi=phi, mpm_mc_c=c, element_path="triaxial", element_confining=s3)
    N = (1 + math.sin(math.radians(phi))) / (1 - math.sin(math.radians(phi)))
    s1 = s3 * N + 2 * c * math.sqrt(N)
    ok = abs(-h[-1, 4] - s1) <= 1e-10 * s1 and abs(-h[-1, 3] - s3) <= 1e-10 * s3
    assert all_true(ok), (h[-1, 3:6], s1)


def test_softening_ends_on_the_residual_mohr_coulomb_line():
    # Claim: with linear softening to c_r = 1 kPa, phi_r = 25 deg at xi_r = 0.01, a
    # triaxial test taken far beyond xi_r ends at sigma_1 = sigma_3 N_phi_r + 2 c_r
    # sqrt(N_phi_r) = 249.53 kPa to 1e-10 (the residual strength is constant there); the
    # peak is higher than the residual.
    h = _element(element_path="triaxial", element_strain=0.1, element_steps=400,
                 mpm_mc_softening_strain=0.01, mpm_mc_c_residual=1e3, mpm_mc_phi_residual=25)
    s = math.sin(math.radians(25))
    N = (1 + s) / (1 - s)
    s1 = 100e3 * N + 2 * 1e3 * math.sqrt(N)
    ok = abs(-h[-1, 4] - s1) <= 1e-10 * s1 and -h[:, 4].min() > s1 * 1.1 and h[-1, 9] > 0.01
    assert all_true(ok), (h[-1, 3:6], s1, -h[:, 4].min())


def test_isotropic_extension_returns_to_the_apex_or_the_cut_off():
    # Claim: pulled in all in-plane directions the stress returns to the apex
    # sigma = c cot(phi) I (8660.25 Pa for c = 5 kPa, phi = 30 deg) to round-off; with a
    # tension cut-off T below it the in-plane stresses stop at T.
    apex = _element(element_path="isotropic", element_strain=0.01)
    cut = _element(element_path="isotropic", element_strain=0.01, mpm_mc_tension=1e3)
    p = 5e3 / math.tan(math.radians(30))
    ok = np.allclose(apex[-1, 3:6], p, rtol=1e-12) and apex[-1, 6] == 0.0
    ok = ok and np.allclose(cut[-1, 3:5], 1e3, rtol=1e-12)
    assert all_true(ok), (apex[-1, 3:7], cut[-1, 3:7])


def test_oedometer_is_elastic_with_k0():
    # Claim: elastic oedometric loading has sigma_h / sigma_v = nu / (1 - nu) (3/7).
    h = _element(element_path="oedometer", element_strain=1e-3)
    ok = abs(h[-1, 3] / h[-1, 4] - 0.3 / 0.7) < 1e-12 and h[-1, 9] == 0.0
    assert all_true(ok), h[-1]


def _tangent_fd(stress_n, szz_n, H, prm):
    """Consistent tangent of the implicit trial against central differences in H."""
    from petscmpm.materials.mohr_coulomb import _trial_implicit

    lam, mu = 1e7 * 0.3 / (1.3 * 0.4), 1e7 / 2.6
    lame = np.array([[lam, mu]])

    def trial(Hp):
        s, z, xi, T = np.zeros((1, 4)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 16))
        _trial_implicit(Hp[None], lame, prm, stress_n[None], np.array([[szz_n]]),
                        np.zeros((1, 1)), s, z, xi, T)
        return s[0], T[0].reshape(4, 4)

    s0, T = trial(H)
    fd = np.empty((4, 4))
    eps = 1e-7
    for j in range(4):
        dp, dm = H.copy(), H.copy()
        dp[j] += eps
        dm[j] -= eps
        fd[:, j] = (trial(dp)[0] - trial(dm)[0]) / (2 * eps)
    # relative to the elastic stiffness lambda + 2 mu (the apex tangent itself is zero)
    return float(np.abs(T - fd).max() / (lam + 2 * mu))


def test_consistent_tangent_matches_finite_differences_on_plane_edge_and_apex():
    # Claim: d sigma / d H of the return matches central differences (step 1e-7 in H:
    # truncation and round-off ~1e-8 of the tangent) to 1e-6 relative at plastic states on
    # the main plane, on both edges and at the apex.
    from petscmpm.materials.mohr_coulomb import mc_return

    phi = math.radians(30)
    # the kernels' parameter row: c, sin phi, cos phi, sin psi, T, c_r, phi_r, xi_r, phi
    prm = np.array([[5e3, math.sin(phi), math.cos(phi), 0.0, 1e300, 5e3, phi, 0.0, phi]])
    lam, mu = 1e7 * 0.3 / (1.3 * 0.4), 1e7 / 2.6
    # trial stresses (xx, xy, xy, yy) and zz; H = 0 (the differences perturb around it)
    cases = {
        "plane": (np.array([-100e3, 50e3, 50e3, -500e3]), -200e3),
        "edge (s1 = s2)": (np.array([-100e3, 5e3, 5e3, -120e3]), -600e3),
        "edge (s2 = s3)": (np.array([-50e3, 0.0, 0.0, -300e3]), -310e3),
        "apex": (np.array([50e3, 1e3, 1e3, 40e3]), 45e3),
    }
    errs, kinds = {}, {}
    for name, (s, z) in cases.items():
        H = np.zeros(4)
        tr = 0.0
        out, M = np.empty(4), np.empty((4, 4))
        kinds[name], _ = mc_return(s[0] + lam * tr + 2 * mu * H[0], s[3] + lam * tr
                                   + 2 * mu * H[3], z + lam * tr, s[1] + mu * (H[1] + H[2]),
                                   lam, mu, *prm[0, :5], out, M)
        errs[name] = _tangent_fd(s, z, H, prm)
    ok = kinds == {"plane": 1, "edge (s1 = s2)": 2, "edge (s2 = s3)": 2, "apex": 3}
    assert all_true(ok and max(errs.values()) < 1e-6), (kinds, errs)


def test_mohr_coulomb_cut_is_rank_independent_with_plastic_points():
    # Claim: an explicit Mohr-Coulomb run (the vertical-cut scene with c = 300 Pa, phi =
    # 15 deg, yielding under the rising gravity) gives the same energies on 1 rank as on 2
    # to 1e-12 of the total, with plastic points on both ranks (~500 each).
    import json
    import os
    import tempfile

    from mpmtest import COMM, PYTHON, read_opts_file, run_case, run_child

    # the grid cut at 2.5 m so that the ranks split the block (plastic points on both)
    o = {**read_opts_file("scene_vertical_cut.opts"), "scene_domain": "0,0,2.5,1.25",
         "body_clay_material": "mohr_coulomb", "body_clay_mc_c": 300,
         "body_clay_mc_phi": 15, "mpm_max_steps": 100, "mpm_monitor": 0}
    o.pop("body_clay_tresca_su")
    sim = run_case(o)
    two = sim.summary
    with sim.particles.access("plastic_shear_strain") as xi:
        plastic_here = bool((xi > 0).any())
    plastic_both = all_true(plastic_here)
    d = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None, root=0)
    js = os.path.join(d, "one.json")
    args = [PYTHON, "-m", "petscmpm"] + [w for k, v in o.items() for w in (f"-{k}", str(v))]
    rc, out, err = run_child(args + ["-mpm_summary", js])
    one = None
    if COMM.rank == 0 and rc == 0:
        with open(js) as fh:
            one = json.load(fh)
    one = COMM.bcast(one, root=0)
    scale = two["energy"]["kinetic"] + two["energy"]["strain"]
    ok = rc == 0 and all(abs(one["energy"][k] - two["energy"][k]) <= 1e-12 * scale
                         for k in ("kinetic", "strain"))
    assert all_true(ok and plastic_both and two["energy"]["kinetic"] > 0), (rc, err[-800:])


@pytest.mark.parametrize("extra,expect", [
    ({"mpm_mc_phi": 95}, "option -mpm_mc_phi: value '95' is not allowed"),
    ({"mpm_mc_phi": -5}, "option -mpm_mc_phi: value '-5' is not allowed"),
    ({"mpm_mc_psi": 40}, "the dilatancy angle must not exceed -mpm_mc_phi 30"),
    ({"mpm_mc_c": -1}, "option -mpm_mc_c: value '-1' is not allowed"),
    ({"mpm_mc_psi": 10, "mpm_mc_softening_strain": 0.1, "mpm_mc_phi_residual": 5},
     "option -mpm_mc_phi_residual: value 5 is not allowed"),
])
def test_bad_mohr_coulomb_parameters_are_one_line(extra, expect):
    from petscmpm.errors import UserError

    msg = ""
    try:
        _element(**extra)
    except UserError as exc:
        msg = str(exc)
    assert all_true(expect in msg and "\n" not in msg), msg


def test_implicit_newton_converges_quadratically_on_a_yielding_cut():
    # Claim: with the consistent tangent, Newton converges quadratically on Mohr-Coulomb
    # load steps with plastic points (a vertical cut, c = 4 kPa, phi = 20 deg, gravity in 4
    # quasi-static load steps, GMRES: the non-associated tangent is not symmetric): the
    # rate p_k = log(r_{k+1}/r_k) / log(r_k/r_{k-1}) of the last iterations above the
    # round-off floor (1e-12 r_0; KSP rtol 1e-13) is >= 1.8 (measured 1.88 and 3.8).
    from mpmtest import newton_rates, read_opts_file, run_case

    o = read_opts_file("scene_vertical_cut.opts")
    for k in ("body_clay_tresca_su", "scene_gravity_ramp", "mpm_damping", "mpm_cfl",
              "mpm_monitor"):
        o.pop(k)
    o.update({"body_clay_material": "mohr_coulomb", "body_clay_mc_c": 4000,
              "body_clay_mc_phi": 20, "mpm_stepper": "implicit",
              "mpm_implicit_mode": "quasistatic", "mpm_load_steps": 4, "mpm_final_time": 1,
              "ksp_type": "gmres", "ksp_gmres_restart": 200, "pc_type": "gamg",
              "ksp_rtol": 1e-13, "snes_rtol": 1e-12, "snes_atol": 1e-7,
              "scene_domain": "0,0,3,1.25", "mpm_h": 0.125})
    sim = run_case(o)
    rates = newton_rates(sim.stepper.history, 4)
    with sim.particles.access("plastic_shear_strain") as xi:
        plastic = int((xi > 0).sum())
    plastic = sum(__import__("mpmtest").COMM.allgather(plastic))
    assert all_true(len(rates) >= 2 and min(rates) >= 1.8 and plastic > 0), rates
