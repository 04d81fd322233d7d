"""Rigid bodies and their friction contact (petscmpm/rigid.py): momentum, separation,
Coulomb friction on a rigid plane, a free body coming to rest, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, rank_difference, read_opts_file, run_case
from petsc4py import PETSc

from petscmpm.errors import UserError

# an elastic block at rest struck by a free rigid disk moving at 1 m/s, no gravity
COLLISION = {
    "mpm_case": "scene", "mpm_dim": 2, "scene_domain": "0,0,1.5,0.5",
    "scene_bodies": "block,ball",
    "body_block_geometry": "box:0.5,0.1,0.8,0.4", "body_block_material": "linear_elastic",
    "body_block_E": 1e6, "body_block_nu": 0.3, "body_block_density": 1000,
    "body_ball_rigid": "true", "body_ball_geometry": "disk:0.3,0.25,0.08",
    "body_ball_motion": "free", "body_ball_density": 1000, "body_ball_velocity": "1,0",
    "mpm_h": 0.025, "mpm_ppc": 2, "mpm_shape": "ugimp", "mpm_final_time": 0.4,
}


def _momentum(sim):
    with sim.particles.access("mass", "v") as (m, v):
        p = COMM.allreduce((m * v).sum(axis=0))
    body = sim.case.rigid[0]
    return p, body.mass * body.velocity


def test_collision_conserves_momentum_and_the_disk_rebounds():
    # Claim: the contact impulses act on the block and the disk in equal and opposite
    # measure, so block + disk momentum stays M V0 (M = 1000 x the area of the disk's
    # 256-gon, 1e-4 below pi 0.08^2) to round-off through the impact (measured 1.1e-11
    # after 1187 steps: the sum of the internal forces is zero only to round-off; bound
    # 1e-10); frictionless contact lets go: after
    # the impact the disk moves slower than 1 m/s, the block forward, and the contact force
    # is zero again at the end (no adhesion).
    sim = run_case(COLLISION)
    p_soil, p_body = _momentum(sim)
    p0 = sim.case.rigid[0].mass * 1.0
    err = np.abs(p_soil + p_body - [p0, 0.0]).max() / p0
    ball = sim.summary["rigid"]["ball"]
    PETSc.Sys.Print(f"\ncollision: momentum error {err:.2e}, disk velocity {ball['velocity']}, "
                    f"block momentum {p_soil}, force {ball['force']}")
    assert all_true(err < 1e-10 and ball["velocity"][0] < 0.9 and p_soil[0] > 0.1 * p0
                    and np.abs(ball["force"]).max() == 0.0)


def test_free_body_on_an_elastic_layer_balances_momentum_with_the_base_reactions():
    # Claim: a free rigid block dropped onto an elastic layer on a fixed base: the block's
    # plus the layer's momentum equal gravity's impulse plus the impulse of the reactions
    # at the fixed nodes, to 1e-10 (the contact's impulses cancel exactly; FLIP moves the
    # particle momentum by dt sum_i m_i a_i).
    opts = {**COLLISION, "scene_domain": "0,0,1,1", "scene_bodies": "layer,weight",
            "body_layer_geometry": "box:0,0,1,0.3", "body_weight_rigid": "true",
            "body_weight_geometry": "box:0.3,0.35,0.7,0.45", "body_weight_motion": "free",
            "body_weight_density": 2000, "body_weight_velocity": "0,-0.5",
            "mpm_gravity": "0,-9.81", "mpm_bc_ymin": "fixed", "mpm_final_time": 0.3}
    for k in ("body_block_geometry", "body_block_material", "body_block_E", "body_block_nu",
              "body_block_density", "body_ball_rigid", "body_ball_geometry",
              "body_ball_motion", "body_ball_density", "body_ball_velocity"):
        opts.pop(k)
    opts.update({"body_layer_material": "linear_elastic", "body_layer_E": 1e6,
                 "body_layer_nu": 0.3, "body_layer_density": 1000})
    sim = make_sim(opts)
    reaction = np.zeros(2)
    original = sim.case.after_step
    mask = sim.stepper.mask

    def after_step(s, time):
        original(s, time)
        reaction[:] += s._last_dt * (-(s.stepper.node_forces * (1.0 - mask)).sum(axis=0))

    dts = []
    next_dt = sim.stepper.next_dt

    def record_dt(s, remaining):
        dt = next_dt(s, remaining)
        s._last_dt = dt
        dts.append(dt)
        return dt

    sim.stepper.next_dt = record_dt
    sim.case.after_step = after_step
    with sim.particles.access("mass") as m:
        m_soil = COMM.allreduce(float(m.sum()))
    p0 = np.array([0.0, -0.5]) * sim.case.rigid[0].mass
    sim.run()
    p_soil, p_body = _momentum(sim)
    R = COMM.allreduce(reaction)
    M = m_soil + sim.case.rigid[0].mass
    expect = p0 + np.array([0.0, -9.81]) * M * sim.time + R
    err = np.abs(p_soil + p_body - expect).max() / np.abs(expect).max()
    PETSc.Sys.Print(f"\nmomentum balance with base reactions: {err:.2e} (reaction impulse {R})")
    assert all_true(err < 1e-10 and sim.summary["rigid"]["weight"]["force"][1] > 0)


def test_block_on_a_rigid_plane_slides_at_the_coulomb_acceleration():
    # Claim: the incline case with the plane as a rigid body (-incline_plane rigid) gives
    # the Coulomb acceleration g (sin theta - mu cos theta) within 2 % (the plane's nodes
    # are those of the wall variant, so the two agree).
    opts = {**read_opts_file("incline_block.opts"), "incline_plane": "rigid", "mpm_E": 1e8,
            "mpm_final_time": 0.3}
    opts.pop("mpm_summary")
    s = run_case(opts).summary
    PETSc.Sys.Print(f"\nrigid incline: {s['incline']}, errors {s['errors']}")
    assert all_true(s["errors"]["acceleration_rel"] < 0.02
                    and s["errors"]["friction_work_rel"] < 0.02)


def test_rigid_contact_is_rank_independent():
    worst = rank_difference({**COLLISION, "mpm_final_time": 0.15}, ["x", "v", "stress"])
    assert all_true(worst < 1e-12), worst


@pytest.mark.parametrize("extra,needle", [
    ({"body_ball_density": 0}, "-body_ball_mass: value 0 is not allowed"),
    ({"body_ball_geometry": "annulus:0.3,0.25,0.02,0.08"}, "use box:, polygon: or disk:"),
    ({"body_ball_motion": "prescribed", "body_ball_motion_velocity": "1"}, "give vx,vy"),
    ({"body_ball_motion": "prescribed", "body_ball_motion_velocity": "csv:/nonexistent.csv"},
     "body_ball_motion_velocity"),
    ({"contact_friction": -1}, "-contact_friction"),
    ({"contact_ball_block_friction": -0.5}, "-contact_ball_block_friction"),
    ({"mpm_stepper": "implicit"}, "rigid bodies need explicit or genalpha"),
])
def test_bad_rigid_input_is_a_one_line_error(extra, needle):
    with pytest.raises(UserError) as err:
        make_sim({**COLLISION, **extra})
    msg = str(err.value)
    assert needle in msg and "\n" not in msg, msg


def test_restart_continues_the_rigid_body_bit_for_bit():
    # Claim: a collision stopped at step 200 and continued from its checkpoint ends where
    # the uninterrupted 400-step run ends, bit for bit on the same ranks: the body's
    # offset, velocity, force and the coupling's work go through the checkpoint.
    import os
    import tempfile

    d = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-rigid-") if COMM.rank == 0 else None)
    base = {**COLLISION, "mpm_final_time": 10.0, "mpm_max_steps": 400,
            "mpm_checkpoint": os.path.join(d, "c"), "mpm_checkpoint_interval": 200}
    full = run_case(base)
    ref = full.gather_fields(["x", "v"])
    ref_ball = full.summary["rigid"]["ball"]
    run_case({**base, "mpm_max_steps": 200, "mpm_checkpoint": os.path.join(d, "b")})
    cont = run_case({**base, "mpm_checkpoint": os.path.join(d, "e"),
                     "mpm_restart": os.path.join(d, "b-200.h5")})
    got = cont.gather_fields(["x", "v"])
    same = True
    if COMM.rank == 0:
        same = all(np.array_equal(ref[k], got[k]) for k in ("x", "v"))
    same = COMM.bcast(same)
    ball = cont.summary["rigid"]["ball"]
    assert all_true(same and ball["position"] == ref_ball["position"]
                    and ball["velocity"] == ref_ball["velocity"]
                    and cont.summary["energy"]["total"] == full.summary["energy"]["total"])
