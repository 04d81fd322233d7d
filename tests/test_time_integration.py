"""Time integration (issue 4): generalized-alpha parameters and energy, velocity updates,
stress-update orders, impact bar, spinning and colliding disks, rank independence."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, read_opts_file, run_case
from petsc4py import PETSc

from petscmpm.steppers.genalpha_params import genalpha_parameters, spectral_radius

BAR = read_opts_file("impact_bar.opts")
BAR.pop("mpm_monitor")
DISKS = read_opts_file("colliding_disks.opts")
DISKS.pop("mpm_monitor")


def test_genalpha_parameters_match_eq_86_88_and_the_spectral_radius():
    # Claim: eq. 86-88 for rho_b = 0.818 (values by hand: alpha_m = 0.636/1.818, beta =
    # 2.546/(1.818^2 * 1.182), gamma = 1.5 - alpha_m), and the defining properties: the
    # spectral radius at Omega_b equals rho_b (1e-4: the eigenvalues coalesce there, so the
    # root is only square-root well conditioned) and stays 1 for rho_b = 1 below Omega = 2.
    p = genalpha_parameters(0.818)
    ok = (abs(p.alpha_m - 0.636 / 1.818) < 1e-12
          and abs(p.beta - 2.546 / (1.818**2 * 1.182)) < 1e-12
          and abs(p.gamma - (1.5 - 0.636 / 1.818)) < 1e-12
          and abs(spectral_radius(p.alpha_m, p.beta, p.gamma, p.omega_b) - 0.818) < 1e-4
          and p.omega_stable <= p.omega_s)
    one = genalpha_parameters(1.0)
    ok &= (one.alpha_m, one.beta, one.gamma, one.omega_s) == (0.5, 0.5, 1.0, 2.0)
    ok &= all(abs(spectral_radius(0.5, 0.5, 1.0, om) - 1) < 1e-12 for om in (0.1, 1.0, 1.9))
    assert all_true(ok)


def _block_energy_loss(rho_b, cfl, strain="displacement"):
    sim = run_case({"mpm_case": "elastic_block", "mpm_dim": 1, "mpm_h": 1 / 32, "mpm_ppc": 2,
                    "mpm_stepper": "genalpha", "mpm_genalpha_rho_b": rho_b, "mpm_cfl": cfl,
                    "mpm_final_time": 0.05, "mpm_genalpha_strain": strain})
    e0 = 0.5 * 1000 * 0.1**2 * 0.5  # 1/2 rho int (V sin(pi x))^2 dx, V = 0.1 m/s
    return 1 - sim.summary["energy"]["total"] / e0


def test_genalpha_without_damping_conserves_the_energy_of_a_free_vibration():
    # Claim: with rho_b = 1 the scheme has no algorithmic damping: over 2.5 periods of the
    # lowest mode of a linear elastic bar the energy changes by < 1e-3 (measured 3.7e-4 at
    # Courant 0.4, 4.5e-5 at 0.2).  The seed's literal variant (strain from v^{n+1})
    # loses energy at first order in dt: > 10 % here (measured 26.5 %).
    consistent = abs(_block_energy_loss(1.0, 0.4))
    finer = abs(_block_energy_loss(1.0, 0.2))
    seed = _block_energy_loss(1.0, 0.4, "velocity")
    PETSc.Sys.Print(f"\nenergy change: consistent {consistent:.2e} (Courant 0.4), {finer:.2e} "
                    f"(0.2); seed variant {seed:.3f}")
    assert all_true(consistent < 1e-3 and finer < consistent and seed > 0.1)


def _bar(extra):
    return run_case({**BAR, **extra}).summary["errors"]


def test_impact_bar_overshoot_and_energy_after_release():
    # Claims (seed §4.1.3; numbers in docs/time-integration.md):
    # * FLIP overshoots the 1 Pa plateau by > 20 % (Gibbs ringing of the dispersive grid);
    # * generalized-alpha as the seed writes it (strain from v^{n+1}) cuts that at least 3x
    #   at dt = 0.5 h/c (measured 2.4e-1 -> 9e-6); at the seed's dt = 0.05 h/c, Omega = 0.1,
    #   where its spectral radius is 1 - 1e-7, it only gets 1.8x (0.27 -> 0.15);
    # * after release generalized-alpha holds the mechanical energy within 1 % and PIC
    #   loses more (measured -0.06 % / -6.4 % at dt = 0.05 h/c).
    flip = _bar({"mpm_dt": 1e-5})
    seed = _bar({"mpm_dt": 1e-5, "mpm_stepper": "genalpha", "mpm_genalpha_strain": "velocity"})
    ga = _bar({"mpm_stepper": "genalpha"})
    pic = _bar({"mpm_velocity_update": "pic"})
    PETSc.Sys.Print(f"\novershoot FLIP {flip['stress_overshoot']:.3g}, seed genalpha "
                    f"{seed['stress_overshoot']:.3g}; energy drift genalpha "
                    f"{ga['energy_drift_after_release']:.2e}, PIC "
                    f"{pic['energy_drift_after_release']:.2e}")
    ok = (flip["stress_overshoot"] > 0.2
          and seed["stress_overshoot"] * 3 < flip["stress_overshoot"]
          and abs(ga["energy_drift_after_release"]) < 0.01
          and pic["energy_drift_after_release"] < -abs(ga["energy_drift_after_release"]))
    assert all_true(ok)


def _spin(update, steps=1000):
    return run_case({"mpm_case": "spinning_disk", "mpm_dim": 2, "mpm_h": 0.05, "mpm_ppc": 2,
                     "mpm_E": 1e4, "mpm_nu": 0.3, "mpm_velocity_update": update,
                     "mpm_max_steps": steps, "mpm_final_time": 100, "mpm_cfl": 0.3,
                     "mpm_shape": "ugimp" if update == "apic" else "linear"})


def test_apic_conserves_angular_momentum_of_a_spinning_disk_and_pic_loses_energy():
    # Claim: APIC's transfers conserve angular momentum exactly, so over 1000 steps of a
    # freely spinning elastic disk it changes only by round-off (1e-10 relative; measured
    # 1e-13); PIC damps the rotation (kinetic energy falls by more than half).
    apic = _spin("apic").summary["errors"]
    pic = _spin("pic")
    ke0 = 0.5 * 1000 * np.pi * 0.3**4 / 2 * 1.0**2  # 1/2 I omega^2, I = rho pi R^4 / 2
    ke = pic.summary["energy"]["kinetic"]
    PETSc.Sys.Print(f"\nAPIC angular momentum change {apic['angular_momentum_rel_change']:.2e}; "
                    f"PIC kinetic energy {ke:.3g} of {ke0:.3g}")
    assert all_true(apic["angular_momentum_rel_change"] < 1e-10 and ke < 0.5 * ke0)


@pytest.mark.parametrize("extra", [{}, {"mpm_stepper": "genalpha"}])
def test_colliding_disks_rebound_with_momentum_conserved(extra):
    # Claim: no contact law, yet the disks meet, push apart and separate (each disk's mean
    # velocity reverses; the centres end > 0.3 m further apart than at closest approach);
    # linear momentum stays zero to round-off (1e-12 of M v0 = 25 kg m/s).
    sim = run_case({**DISKS, **extra, "mpm_ppc": 2})
    e = sim.summary["errors"]
    p = np.abs(sim.summary["momentum"]["linear"]).max()
    v1 = np.array(e["disk_velocity"][0])
    ok = (np.all(v1 < 0) and e["centre_distance"] > e["min_centre_distance"] + 0.3
          and p < 1e-12 * 25)
    assert all_true(ok), (e, p)


def test_colliding_disks_pic_loses_the_most_energy():
    # Claim (seed Fig. 53-56): PIC dissipates the most of the initial kinetic energy by
    # t = 3.5 s among FLIP, generalized-alpha, XPIC(2) and APIC (losses in the docs).
    # APIC runs with uGIMP: with linear hats it needs dt <= 0.03 h/c here (D_p -> 0 next to
    # nodes; docs/time-integration.md).
    losses = {}
    for name, extra in {"flip": {}, "genalpha": {"mpm_stepper": "genalpha"},
                        "xpic": {"mpm_velocity_update": "xpic"},
                        "apic": {"mpm_velocity_update": "apic", "mpm_shape": "ugimp"},
                        "pic": {"mpm_velocity_update": "pic"}}.items():
        sim = run_case({**DISKS, **extra, "mpm_ppc": 2})
        e0 = sim.summary["energy"]  # final
        losses[name] = 1 - e0["total"] / sim.case.initial_energy
    PETSc.Sys.Print("\nenergy loss at 3.5 s: " + ", ".join(f"{k} {v:.3f}"
                                                        for k, v in losses.items()))
    assert all_true(max(losses, key=losses.get) == "pic")


SCHEMES = [{}, {"mpm_velocity_update": "pic"},
           {"mpm_velocity_update": "blend", "mpm_flip_fraction": 0.9},
           {"mpm_velocity_update": "apic"}, {"mpm_velocity_update": "xpic"},
           {"mpm_scheme": "usf"}, {"mpm_scheme": "musl"}, {"mpm_projection": "gradient"},
           {"mpm_stepper": "genalpha"}, {"mpm_projection": "imls"},
           {"mpm_projection": "imls", "mpm_shape": "cpdi1"},
           {"mpm_projection": "imls", "mpm_shape": "cpdi2", "mpm_scheme": "musl"},
           {"mpm_antilocking": "cell"}, {"mpm_antilocking": "node", "mpm_scheme": "musl"}]


@pytest.mark.parametrize("extra", SCHEMES, ids=lambda e: "-".join(map(str, e.values())) or "flip")
def test_every_scheme_gives_the_same_fields_on_1_and_2_ranks(extra):
    # Claim: 1e-12 relative between 1 and 2 ranks, with particles crossing the rank
    # boundary (2D vibration MMS, A = 0.1, checked: migrations > 0).
    opts = read_opts_file("mms_vibration_2d.opts")
    opts.pop("mpm_monitor")
    opts.update({"mms_amplitude": 0.1, "mpm_h": 1 / 16, "mpm_final_time": 0.006,
                 "mpm_shape": "ugimp", **extra})
    two = run_case(opts)
    f2 = two.gather_fields(["x", "v", "stress"])
    migrated = COMM.allreduce(two.migrated)
    worst = 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(["x", "v", "stress"])
        for k in ("x", "v", "stress"):
            worst = max(worst, np.abs(f1[k] - f2[k]).max() / np.abs(f1[k]).max())
    worst = COMM.bcast(worst)
    assert all_true(worst < 1e-12 and migrated > 0), (worst, migrated)


def test_cfl_on_the_current_density_follows_the_largest_dilation():
    # Claim (theory.md, "Time step"): -mpm_cfl_density current takes the wave speed on the
    # current density, c sqrt(J_max) with J_max = max_p det F_p over all ranks; one particle
    # of an elastic block stretched to J = 4 (on whichever rank holds it) halves the CFL
    # time step (sqrt(4) = 2 is a multiple of the 1/1024 rounding: exact); the initial
    # density (the default) ignores it.
    base = {"mpm_case": "elastic_block", "mpm_dim": 2, "mpm_h": 0.05, "mpm_max_steps": 1,
            "mpm_cfl_velocity": "false", "block_velocity": 0}
    steps = {}
    for density in ("initial", "current"):
        sim = make_sim({**base, "mpm_cfl_density": density})
        dt0 = sim.stepper.stable_dt(sim)
        with sim.particles.access("F", "id") as (F, ids):
            F[ids[:, 0] == 7, 0] = 4.0  # F = diag(4, 1): J = 4
        if density == "current":
            from petscmpm.steppers.explicit import current_dilation

            sim.stepper.dilation = current_dilation(sim)
        steps[density] = (dt0, sim.stepper.stable_dt(sim))
    (i0, i1), (c0, c1) = steps["initial"], steps["current"]
    assert all_true(i0 == i1 == c0 and c1 == 0.5 * c0), steps
