"""Tresca clay (seed §3.1): stress paths against closed-form solutions; MPM runs on 2 ranks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, read_opts_file, run_case
from petsc4py import PETSc

E, NU, SU = 1.0e6, 0.3, 1.0e3
G = E / (2 * (1 + NU))
BOX = {"mpm_case": "mms_vibration", "mpm_dim": 2, "mms_amplitude": 0.0,
       "mpm_final_time": 1e-3, "mpm_h": 0.25, "mpm_ppc": 1, "mpm_material": "tresca",
       "mpm_E": E, "mpm_nu": NU, "mpm_tresca_su": SU}


def _pure_shear(extra, gdot, steps, gamma_end):
    """Drive every particle with the spin-free pure shear D = diag(gdot/2, -gdot/2)
    (engineering shear rate gdot in the 45-degree axes) up to gamma_end; returns the shear
    strain and the in-plane maximum shear stress after each step (particle 0)."""
    sim = make_sim({**BOX, **extra})
    n = sim.particles.local_size
    L = np.zeros((n, 4))
    L[:, 0], L[:, 3] = 0.5 * gdot, -0.5 * gdot
    dt = gamma_end / gdot / steps
    gam, tau = [], []
    for k in range(steps):
        sim.material.update(sim.particles, L, dt)
        with sim.particles.access("stress", "plastic_shear_strain") as (s, xi):
            gam.append((k + 1) * dt * gdot)
            tau.append(math.hypot(0.5 * (s[0, 0] - s[0, 3]), s[0, 1]) if n else 0.0)
    return np.array(gam), np.array(tau)


def test_tresca_pure_shear_is_elastic_then_perfectly_plastic_at_su():
    # Claim: tau = G gamma up to gamma = su/G, then tau = su exactly (the radial return puts
    # the stress on the surface); no spin, so the rate form integrates the elastic part
    # exactly.  Tolerance 1e-12 relative (round-off of 400 increments).
    gam, tau = _pure_shear({}, 1.0, 400, 4 * SU / G)
    exact = np.minimum(G * gam, SU)
    err = COMM.allreduce(float(np.abs(tau - exact).max() / SU), op=_max())
    PETSc.Sys.Print(f"\npure shear, perfect plasticity: max |tau - exact| / su = {err:.2e}")
    assert all_true(err < 1e-12)


def test_tresca_strength_follows_the_strain_rate_power_law():
    # Claim (seed eq. 64): at gamma_dot = 100 gamma_dot_ref with beta = 0.06 the plateau is
    # su (100)^0.06 = 1.318 su, and below the reference rate it stays at su.  1e-12 relative.
    ext = {"mpm_tresca_beta": 0.06, "mpm_tresca_rate_ref": 0.01}
    fast = _pure_shear(ext, 1.0, 200, 4 * SU / G)[1][-1]
    slow = _pure_shear(ext, 0.005, 200, 4 * SU / G)[1][-1]
    ok = abs(fast / (SU * 100 ** 0.06) - 1) < 1e-12 and abs(slow / SU - 1) < 1e-12
    PETSc.Sys.Print(f"\nrate law: plateau {fast / SU:.6f} su (exact {100 ** 0.06:.6f}), slow "
                    f"{slow / SU:.6f} su")
    assert all_true(ok)


def _softening_error(extra, st, xi95):
    """Largest |tau - exact| / su over monotonic pure shear to gamma = 0.2 against
    gamma = tau/G + xi, tau = su [1/S_t + (1 - 1/S_t) exp(-3 xi / xi_95)] (eq. 67; the
    exact tau(gamma) by bisection of the scalar equation), and the final tau / su."""
    gam, tau = _pure_shear({"mpm_tresca_sensitivity": st, **extra}, 1.0, 500, 0.2)

    def strength(xi):
        return SU * (1 / st + (1 - 1 / st) * math.exp(-3 * xi / xi95))

    def exact(g):
        if G * g <= SU:
            return G * g
        lo, hi = 0.0, g  # xi: g - strength(xi)/G - xi = 0, decreasing in xi
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if g - strength(mid) / G - mid > 0 else (lo, mid)
        return strength(0.5 * (lo + hi))

    ex = np.array([exact(g) for g in gam])
    return COMM.allreduce(float(np.abs(tau - ex).max() / SU), op=_max()), tau[-1] / SU


def test_tresca_softening_follows_the_closed_form_monotonic_curve():
    # Claim (seed eq. 67): with S_t = 3, xi_95 = 0.05, monotonic shear satisfies
    # gamma = tau/G + xi with tau = su [1/S_t + (1 - 1/S_t) exp(-3 xi / xi_95)]; the return
    # solves for the plastic increment at the end of the step, so the discrete path lies on
    # that curve.  1e-10 relative (the bisection's tolerance).  At gamma = 0.2 the strength
    # is within 0.1 % of su/S_t.
    st = 3.0
    err, final = _softening_error({"mpm_tresca_xi95": 0.05}, st, 0.05)
    PETSc.Sys.Print(f"\nsoftening: max |tau - exact| / su = {err:.2e}, final tau/su "
                    f"{final:.5f} (remoulded {1 / st:.5f})")
    assert all_true(err < 1e-10 and abs(final - 1 / st) < 1e-3 / st)


def test_tresca_band_thickness_scales_the_softening_strain_by_t_over_h():
    # Claim (seed §3.4.2): a shear band of thickness t = 0.05 m on cells of h = 0.25 m
    # softens over xi_95 t/h = 0.2 xi_95: the path is eq. 67's closed form with xi_95 =
    # 0.01 to the same 1e-10; with t >= h nothing changes (xi_95 = 0.05 again).
    st = 3.0
    band = {"mpm_tresca_xi95": 0.05, "mpm_tresca_band_thickness": 0.05}
    err, _ = _softening_error(band, st, 0.01)
    err_thick, _ = _softening_error({**band, "mpm_tresca_band_thickness": 0.5}, st, 0.05)
    PETSc.Sys.Print(f"\nband: {err:.2e} (t < h), {err_thick:.2e} (t > h)")
    assert all_true(err < 1e-10 and err_thick < 1e-10)


def test_tresca_tension_cutoff_caps_the_mean_stress_and_keeps_the_deviator():
    # Claim: under isotropic stretching D = diag(d, d) the mean total stress
    # (s_xx + s_yy + s_zz)/3 rises elastically to the cut-off T = 5 kPa and stays there
    # (an isotropic shift after the return), while a superposed pure shear still yields at
    # tau = su: the deviator is the return's.  Exact to round-off (bound 1e-9 relative).
    extra = {"mpm_tresca_tension": 5e3}
    sim = make_sim({**BOX, **extra})
    n = sim.particles.local_size
    L = np.zeros((n, 4))
    L[:, 0], L[:, 3] = 1e-2 + 0.5, 1e-2 - 0.5  # stretching (K tr D t = 33 kPa) + shear
    for _ in range(200):
        sim.material.update(sim.particles, L, 1e-2)
    with sim.particles.access("stress", "stress_zz") as (s, z):
        mean = (s[:, 0] + s[:, 3] + z[:, 0]) / 3.0 if n else np.zeros(0)
        tau = np.hypot(0.5 * (s[:, 0] - s[:, 3]), s[:, 1]) if n else np.zeros(0)
    err = COMM.allreduce(float(np.abs(mean - 5e3).max(initial=0.0)) / 5e3, op=_max())
    err_t = COMM.allreduce(float(np.abs(tau - SU).max(initial=0.0)) / SU, op=_max())
    PETSc.Sys.Print(f"\ntension cut-off: mean stress error {err:.1e}, tau error {err_t:.1e}")
    assert all_true(err < 1e-9 and err_t < 1e-9)


def test_tresca_tension_gap_closes_before_pressure_builds():
    # Claim: with -mpm_tresca_tension_gap the volume the cut-off lets open (T = 0, from a
    # stress-free state every step of isotropic stretch D = diag(d, d) is cut: the gap
    # gains K tr(D) dt / K = tr(D) dt) is recovered first on compression: 100 steps of
    # stretch, then 100 of D = -diag(d, d) leave the mean stress at 0, and 50 more give
    # the elastic -K tr(D) t of 50 steps; without the gap all 150 compress elastically.
    # The wave speed's dilation of the opened particle is its elastic part (J e^-g = 1 up
    # to the O(d dt)^2 difference of det F's product and the gap's sum: clipped at 1)
    # while det F = (1 + d dt)^200 = 1.22.  Round-off bound 1e-9 relative to K tr(D) t.
    K = E * NU / ((1 + NU) * (1 - 2 * NU)) + 2.0 * G / 3.0
    d, dt = 1e-3, 1.0
    out = {}
    for gap in (True, False):
        sim = make_sim({**BOX, "mpm_tresca_tension": 0.0, "mpm_tresca_surface": "principal",
                        "mpm_tresca_tension_gap": gap})
        n = sim.particles.local_size
        L = np.zeros((n, 4))
        means = []
        for k in range(250):
            L[:, 0] = L[:, 3] = d if k < 100 else -d
            sim.material.update(sim.particles, L, dt)
            with sim.particles.access("stress", "stress_zz") as (s, z):
                means.append(float((s[:, 0] + s[:, 3] + z[:, 0]).max(initial=-np.inf)) / 3)
            if k == 99 and gap:
                jw = COMM.allreduce(sim.material.wave_dilation(sim.particles), op=_max())
                with sim.particles.access("F") as F:
                    jf = COMM.allreduce(float(np.max(F[:, 0] * F[:, 3], initial=1.0)),
                                        op=_max())
        out[gap] = np.array([COMM.allreduce(m, op=_max()) for m in means])
    scale = K * 2 * d * dt * 50
    err_closed = float(np.abs(out[True][100:200]).max()) / scale
    err_after = abs(out[True][-1] + scale) / scale
    err_none = abs(out[False][-1] + 3 * scale) / scale
    PETSc.Sys.Print(f"\ntension gap: mean while closing {err_closed:.1e}, after "
                    f"{err_after:.1e}, without the gap {err_none:.1e}; dilation {jw:.6f} "
                    f"(det F {jf:.4f})")
    assert all_true(err_closed < 1e-9 and err_after < 1e-9 and err_none < 1e-9
                    and jw == 1.0 and abs(jf - (1 + d * dt) ** 200) < 1e-9)


def test_tension_gap_is_refused_with_node_antilocking_and_needs_a_cutoff():
    # Claim: the combination measured to create energy is a one-line error naming the
    # option, and the gap without a cut-off to open it is an unused option
    from petscmpm.errors import UserError

    base = {**BOX, "mpm_tresca_tension": 0.0, "mpm_tresca_tension_gap": True}
    with pytest.raises(UserError) as err:
        make_sim({**base, "mpm_antilocking": "node"})
    msg = str(err.value)
    assert "-mpm_tresca_tension_gap: value true is not allowed with -mpm_antilocking node" \
        in msg and "\n" not in msg, msg
    make_sim({**base, "mpm_antilocking": "cell"})  # accepted
    with pytest.raises(UserError) as err:
        make_sim({**BOX, "mpm_tresca_tension_gap": True})
    assert "mpm_tresca_tension_gap" in str(err.value), str(err.value)


def _principal_shear(stress, szz):
    """(sigma_1 - sigma_3)/2 over the in-plane principal stresses and sigma_zz, per particle."""
    m = 0.5 * (stress[:, 0] + stress[:, 3])
    r = np.hypot(0.5 * (stress[:, 0] - stress[:, 3]), stress[:, 1])
    hi = np.maximum(m + r, szz[:, 0])
    lo = np.minimum(m - r, szz[:, 0])
    return 0.5 * (hi - lo)


@pytest.mark.parametrize("surface", ["plane", "principal"])
def test_tresca_dilating_clay_keeps_sigma_zz_on_the_surface_only_with_principal(surface):
    # Claim: under plane-strain dilation with no tension (T = 0) plus shear, D = diag(d + s,
    # d - s), the mean stress is pinned at 0 and the volume grows freely, so the seed's
    # in-plane return leaves sigma_zz behind the in-plane mean by G tr(D) t (here G 0.1 =
    # 38 s_u): the principal shear stress (sigma_1 - sigma_3)/2 reaches ~20 s_u, asserted
    # > 10 s_u (the cause of the landslide debris's energy gain, docs/sainte_monique.md).  With
    # -mpm_tresca_surface principal it stays at s_u (1e-9 relative, round-off of 200
    # returns) with the mean still 0, and pure shear alone gives the same path as the plane
    # surface (sigma_zz is the intermediate principal stress there: 1e-12).
    sim = make_sim({**BOX, "mpm_tresca_tension": 0.0, "mpm_tresca_surface": surface})
    n = sim.particles.local_size
    L = np.zeros((n, 4))
    L[:, 0], L[:, 3] = 5e-4 + 0.5e-2, 5e-4 - 0.5e-2  # tr(D) t = 0.1 over 200 steps of 1
    for _ in range(200):
        sim.material.update(sim.particles, L, 1.0)
    with sim.particles.access("stress", "stress_zz") as (s, z):
        tau = _principal_shear(s, z) if n else np.zeros(0)
        mean = (s[:, 0] + s[:, 3] + z[:, 0]) / 3.0 if n else np.zeros(0)
    tmax = COMM.allreduce(float(tau.max(initial=0.0)) / SU, op=_max())
    mmax = COMM.allreduce(float(np.abs(mean).max(initial=0.0)) / SU, op=_max())
    gam, tau_shear = _pure_shear({"mpm_tresca_surface": surface}, 1.0, 400, 4 * SU / G)
    err = COMM.allreduce(float(np.abs(tau_shear - np.minimum(G * gam, SU)).max() / SU),
                         op=_max())
    PETSc.Sys.Print(f"\n{surface}: (s1 - s3)/2 = {tmax:.4f} su after dilation 0.1, |mean| "
                    f"{mmax:.1e} su; pure shear error {err:.1e}")
    if surface == "plane":
        assert all_true(tmax > 10.0)
    else:
        assert all_true(abs(tmax - 1.0) < 1e-9 and mmax < 1e-9 and err < 1e-12)


def test_tresca_mpm_run_yields_and_is_the_same_on_1_and_2_ranks():
    # Claim: the 2D vibration at A = 0.1 with a weak Tresca clay (su = 1e5 Pa, E = 1e7 Pa)
    # yields (plastic shear strain > 0 somewhere) and the particle fields agree to 1e-12
    # relative between 1 and 2 ranks, with particles crossing the rank boundary.
    opts = read_opts_file("mms_vibration_2d.opts")
    opts.pop("mpm_monitor")
    opts.update({"mms_amplitude": 0.1, "mpm_h": 1 / 16, "mpm_final_time": 0.006,
                 "mpm_shape": "cpdi1", "mpm_material": "tresca", "mpm_tresca_su": 1e5})
    two = run_case(opts)
    f2 = two.gather_fields(["x", "v", "stress", "plastic_shear_strain"])
    migrated = COMM.allreduce(two.migrated)
    worst, yielded = 0.0, 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(
            ["x", "v", "stress", "plastic_shear_strain"])
        yielded = float(f1["plastic_shear_strain"].max())
        for k in ("x", "v", "stress", "plastic_shear_strain"):
            worst = max(worst, np.abs(f1[k] - f2[k]).max() / max(np.abs(f1[k]).max(), 1e-300))
    worst, yielded = COMM.bcast((worst, yielded))
    PETSc.Sys.Print(f"\nTresca MPM: max plastic shear strain {yielded:.3e}, 1 vs 2 ranks "
                    f"{worst:.2e}, {migrated} migrations")
    assert all_true(worst < 1e-12 and yielded > 0 and migrated > 0)


def _max():
    from mpi4py import MPI

    return MPI.MAX


def test_vertical_cut_stands_below_the_lower_bound_and_collapses_above_the_upper_bound():
    # Claim (limit analysis, cases/vertical_cut.py): a vertical cut in Tresca clay stands
    # for N = rho g H / s_u below the lower bound 2 and collapses above the upper bound
    # 3.83.  h = H/16, 4 ppc, gravity ramped over 0.5 s, damping 10/s, t = 3 s.  Measured:
    # N = 2: max displacement 0.0092 H (the elastic settlement rho g H^2 / E is 0.02 H),
    # N = 6: 0.29 H with the crest down by 0.17 H and still moving.  Thresholds 0.02 and
    # 0.2: a factor > 2 from both measurements, and the two regimes differ by 30x.
    opts = read_opts_file("vertical_cut.opts")
    opts.pop("mpm_monitor")
    opts["mpm_final_time"] = 3
    res = {n: run_case({**opts, "mpm_tresca_su": 2e4 / n}).summary["errors"] for n in (2, 6)}
    PETSc.Sys.Print(f"\nvertical cut: N = 2 {res[2]}, N = 6 {res[6]}")
    assert all_true(res[2]["max_displacement"] < 0.02 and res[6]["max_displacement"] > 0.2
                    and res[6]["crest_settlement"] > 0.1)


def test_implicit_tresca_matches_the_damped_explicit_cut_and_newton_converges():
    # Claim: the implicit quasi-static stepper with the small-strain Tresca return and its
    # consistent tangent reaches the static state the damped explicit run relaxes to: at
    # N = 2, 10 load steps, max displacement 0.009199 H against 0.009213 H (0.15 %;
    # asserted 1 %, the explicit run's residual motion).  At N = 3.5, where a large plastic
    # zone forms, Newton takes 39 iterations for the 10 load steps; with the elastic
    # tangent in its place it does not converge at step 6 even after 4 cuts.  Asserted: at
    # most 6 Newton iterations per load step on average.
    opts = read_opts_file("vertical_cut.opts")
    for k in ("mpm_monitor", "mpm_damping", "mpm_cfl", "mpm_final_time"):
        opts.pop(k)
    implicit = {**opts, "mpm_stepper": "implicit", "mpm_final_time": 1, "cut_ramp": 1,
                "mpm_load_steps": 10}
    imp = run_case({**implicit, "mpm_tresca_su": 1e4}).summary["errors"]["max_displacement"]
    exp = run_case({**read_opts_file("vertical_cut.opts"), "mpm_monitor": 0,
                    "mpm_final_time": 3, "mpm_tresca_su": 1e4}).summary["errors"]
    its = run_case({**implicit, "mpm_tresca_su": 2e4 / 3.5}).summary["time_integration"]
    PETSc.Sys.Print(f"\nimplicit cut N = 2: {imp:.6f} H, explicit {exp['max_displacement']:.6f} "
                    f"H; N = 3.5: {its['newton_iterations']} Newton iterations")
    assert all_true(abs(imp / exp["max_displacement"] - 1) < 0.01
                    and its["newton_iterations"] <= 60)


@pytest.mark.parametrize("a,b,w,su", [(205.0, 3.86, 51.0, 2757.0), (0.05, 7.48, 24.0, 2163.0)])
def test_water_content_gives_the_seeds_strengths(a, b, w, su):
    # Claim (seed eq. 69, issue 15): s_u,ref = a (w/100)^-b with w in % and a the strength
    # at w = 100 %: the fall-cone kaolin (a = 0.205 kPa, b = 3.86) has 2.75 kPa at w = 51 %,
    # the quick clay (a = 0.05 Pa, b = 7.48) 2.16 kPa at w = 24 % (to the 4 digits quoted).
    o = read_opts_file("footing_tresca.opts")
    o.pop("body_clay_tresca_su")
    o.update(body_clay_tresca_water_content=w, body_clay_tresca_a=a, body_clay_tresca_b=b,
             mpm_final_time=1e-4)
    o.pop("mpm_output", None)
    o.pop("mpm_output_interval", None)
    o.pop("mpm_summary", None)
    o.pop("footing_curve_file", None)
    sim = run_case(o)
    mat = next(iter(sim.material))
    assert all_true(abs(mat.su_ref / su - 1) < 5e-4), mat.su_ref


@pytest.mark.parametrize("szz0", [0.0, -3.0e3], ids=["zz-intermediate", "zz-minor"])
def test_implicit_principal_tresca_tangent_is_the_derivative_of_its_return(szz0):
    # Claim: the implicit trial on the principal surface returns onto (s1 - s3)/2 = s_u
    # and its tangent d sigma / d H is the derivative of that return: central differences
    # (step 1e-9 of strains ~1e-3: truncation ~1e-12, round-off of kPa stresses over the
    # step ~1e-10 of G; measured 4e-10 to 8e-10) agree to 1e-8 relative to G, with
    # sigma_zz the intermediate principal stress (the in-plane case) and the minor one
    # (the return acts out of the plane).  Perfect plasticity (S_t = 1).
    from petscmpm.materials import tresca

    lam, mu = E * NU / ((1 + NU) * (1 - 2 * NU)), G
    lame = np.array([[lam, mu]])
    prm = np.array([[SU, 0.0, 1.0, 1.0, 1.0]])
    s_n = np.array([[1.0e3, 0.2e3, 0.2e3, -0.5e3]])
    szz_n = np.array([[szz0]])
    xi_n = np.zeros((1, 1))
    H = np.array([[2.0e-3, 0.7e-3, 0.3e-3, -1.5e-3]])

    def trial(Hp):
        out = np.zeros((1, 4))
        z, x, t = np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 16))
        tresca._trial_implicit_principal(Hp, lame, prm, s_n, szz_n, xi_n, out, z, x, t)
        return out[0], z[0, 0], t[0].reshape(4, 4)

    s, z, tang = trial(H)
    m, r = 0.5 * (s[0] + s[3]), np.hypot(0.5 * (s[0] - s[3]), s[1])
    tau = 0.5 * (max(m + r, z) - min(m - r, z))
    worst = 0.0
    for j in range(4):
        d = np.zeros_like(H)
        d[0, j] = 1e-9
        fd = (trial(H + d)[0] - trial(H - d)[0]) / 2e-9
        worst = max(worst, float(np.abs(fd - tang[:, j]).max() / G))
    PETSc.Sys.Print(f"\nprincipal tangent ({szz0:g}): (s1 - s3)/2 = {tau / SU:.12f} su, "
                    f"|tangent - FD| / G = {worst:.1e}")
    assert all_true(abs(tau / SU - 1) < 1e-12 and worst < 1e-8)
