"""Frictional grid walls (petscmpm/walls.py) on the incline-block case (cases/incline_block.py):
Coulomb sliding and sticking, the frictional work, energy, separation, bad input."""

from __future__ import annotations

import math

import pytest
from mpmtest import COMM, all_true, make_sim, rank_difference, read_opts_file, run_case
from petsc4py import PETSc

from petscmpm.errors import UserError


def _incline(**extra):
    opts = {**read_opts_file("incline_block.opts"), **extra}
    opts.pop("mpm_summary")
    return opts


def test_block_slides_at_the_coulomb_acceleration_and_dissipates_the_friction_work():
    # Claim: tan 30 deg > mu = 0.3: the block slides at g (sin 30 - 0.3 cos 30) =
    # 2.3563 m/s^2 (issue: 2 %) and the wall dissipates mu m g cos(theta) times the slip
    # (issue: 2 %).  E = 1e8 Pa (a tenth of the options file's, 3x fewer steps), t = 0.3 s.
    # Measured: acceleration to 1.6e-6 relative, the friction work to 0.9 % (the slip during
    # the gravity ramp, when the normal force is smaller, counted at the full force; 6.5e-4
    # over 0.5 s with E = 1 GPa).
    s = run_case(_incline(mpm_E=1e8, mpm_final_time=0.3)).summary
    e = s["errors"]
    PETSc.Sys.Print(f"\nincline slide: {s['incline']}, errors {e}")
    assert all_true(e["acceleration_rel"] < 0.02 and e["friction_work_rel"] < 0.02)


def test_block_sticks_when_the_friction_angle_exceeds_the_incline():
    # Claim: tan 30 deg < mu = 0.7: a stiff block (0.4 x 0.1 m, E = 1 GPa, nu = 0.3,
    # rho = 2000) stays where it is: the centre moves less than 1e-6 m between 0.1 s and
    # 0.2 s (issue).  Measured 6e-11 m (the block's static shear, rho g sin h^2 / (3G),
    # is 5e-8 m and is reached during the gravity ramp).
    s = run_case(_incline(contact_friction=0.7, mpm_final_time=0.2)).summary
    PETSc.Sys.Print(f"\nincline stick: drift {s['errors']['drift_m']:.3e} m")
    assert all_true(s["errors"]["drift_m"] < 1e-6)


def test_frictionless_wall_conserves_energy():
    # Claim: with mu = 0 the block slides at g sin(theta) and E_kin + E_strain - W_ext
    # stays constant (the normal impulse on a fixed wall does no work): measured 5e-4 of
    # the external work (FLIP's particle energy against the grid's work); bound 2e-3.
    s = run_case(_incline(contact_friction=0.0, mpm_E=1e8, mpm_final_time=0.3)).summary
    en = s["energy"]
    PETSc.Sys.Print(f"\nfrictionless incline: energy {en}")
    assert all_true(abs(en["total"]) < 2e-3 * en["external_work"]
                    and en["friction_dissipation"] == 0.0
                    and s["errors"]["acceleration_rel"] < 0.02)


def test_the_block_leaves_a_frictional_wall_but_not_a_roller():
    # Claim: no adhesion: a block thrown up at 1 m/s off the bottom face (no gravity)
    # leaves a friction:0.5 wall and its centre rises by v t = 0.02 m in 0.02 s (measured
    # 0.02000 m; bound 1 %); a roller holds its bottom nodes, and the block stays (measured
    # -4e-5 m).
    def rise(bc):
        opts = _incline(incline_angle=0.0, incline_g=0.0, mpm_final_time=0.02, mpm_E=1e7,
                        mpm_bc_ymin=bc)
        sim = make_sim(opts)
        with sim.particles.access("v", "x") as (v, x):
            v[:, 1] = 1.0
            y0 = COMM.allreduce(x[:, 1].sum())
        sim.run()
        with sim.particles.access("x") as x:
            return (COMM.allreduce(x[:, 1].sum()) - y0) / sim.particles.global_size

    free, held = rise("friction:0.5"), rise("roller")
    PETSc.Sys.Print(f"\nrise off the wall {free:.5f} m, off a roller {held:.5f} m")
    assert all_true(abs(free - 0.02) < 2e-4 and held < 0.8 * free)


def test_wall_contact_is_rank_independent():
    # Claim: the sliding block on 1 and 2 ranks gives the same particles to 1e-12.
    opts = _incline(mpm_E=1e7, mpm_final_time=0.05, mpm_h=0.05)
    worst = rank_difference(opts, ["x", "v", "stress"])
    assert all_true(worst < 1e-12), worst


@pytest.mark.parametrize("extra,needle", [
    ({"mpm_bc_ymin": "friction:-1"}, "-mpm_bc_ymin: value 'friction:-1' is not allowed"),
    ({"mpm_bc_ymax": "friction:abc"}, "must be a finite number >= 0"),
    ({"mpm_bc_xmax": "sticky"}, "allowed: free|roller|fixed|friction:MU"),
    ({"contact_friction": -0.1}, "-contact_friction"),
    ({"mpm_stepper": "implicit"}, "frictional walls need explicit or genalpha"),
])
def test_bad_wall_input_is_a_one_line_error(extra, needle):
    with pytest.raises(UserError) as err:
        make_sim(_incline(**extra))
    msg = str(err.value)
    assert needle in msg and "\n" not in msg, msg


def test_exact_acceleration_formula():
    # the case's closed form: g (sin theta - mu cos theta), zero when it sticks
    from cases.incline_block import InclineBlock

    case = InclineBlock.__new__(InclineBlock)
    case.theta, case.g, case.mu = 30.0, 9.81, 0.3
    assert math.isclose(case.exact_acceleration(), 9.81 * (0.5 - 0.3 * math.cos(math.pi / 6)))
    case.mu = 0.7
    assert case.exact_acceleration() == 0.0
