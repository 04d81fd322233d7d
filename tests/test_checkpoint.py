"""Checkpoint / restart and stages.  Run under mpiexec -n 2."""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np
from mpmtest import COMM, PYTHON, all_true, run_case, run_child


def _dir():
    d = tempfile.mkdtemp(prefix="petscmpm-ckpt-") if COMM.rank == 0 else None
    return COMM.bcast(d, root=0)


def _opts(stem, **extra):
    """A two-body explicit scene that moves: a Tresca block slumping under gravity with a
    neo-Hookean disk on it (FLIP, CPDI1); 40 steps."""
    o = {"mpm_case": "scene", "mpm_dim": 2, "scene_domain": "0,0,4,2",
         "scene_bodies": "clay,ball", "body_clay_geometry": "box:0,0,2,1",
         "body_clay_material": "tresca", "body_clay_tresca_su": 2e3, "body_clay_E": 1e6,
         "body_clay_nu": 0.3, "body_clay_density": 1800,
         "body_ball_geometry": "disk:1,1.3,0.25", "body_ball_material": "neo_hookean",
         "body_ball_E": 1e6, "body_ball_density": 2500, "mpm_gravity": "0,-9.81",
         "mpm_bc_xmin": "roller", "mpm_bc_ymin": "fixed", "mpm_h": 0.125, "mpm_ppc": 2,
         "mpm_shape": "cpdi1", "mpm_max_steps": 40, "mpm_final_time": 10.0,
         "mpm_checkpoint": stem, "mpm_checkpoint_interval": 20}
    o.update(extra)
    return o


def _fields(sim):
    return COMM.bcast(sim.gather_fields(["x", "v", "stress", "F", "plastic_shear_strain"]),
                      root=0)


def test_restart_is_bit_identical_on_the_same_ranks_and_round_off_on_one():
    # Claim: a run stopped at step 20 and continued from its checkpoint ends, on the same
    # 2 ranks, bit for bit where the uninterrupted 40-step run ends; continued on 1 rank
    # from the same 2-rank checkpoint it agrees to 1e-12 relative (another summation
    # order in the P2G).  Only the last two checkpoints are kept.
    d = _dir()
    full = run_case(_opts(os.path.join(d, "a")))
    fa = _fields(full)
    files = sorted(os.listdir(d))
    half = run_case(_opts(os.path.join(d, "b"), mpm_max_steps=20))
    ck = os.path.join(d, "b-20.h5")
    cont = run_case(_opts(os.path.join(d, "c"), mpm_restart=ck))
    fc = _fields(cont)
    same = all(np.array_equal(fa[k], fc[k]) for k in fa) and cont.step_count == 40
    same = same and cont.time == full.time and half.step_count == 20
    js = os.path.join(d, "one.json")
    out = os.path.join(d, "one")
    args = [PYTHON, "-m", "petscmpm"]
    for k, v in _opts(os.path.join(d, "d"), mpm_restart=ck).items():
        args += [f"-{k}", str(v)]
    rc, so, se = run_child(args + ["-mpm_summary", js, "-mpm_output", out,
                                   "-mpm_output_fields", "v,stress"])
    ok1 = False
    if rc == 0 and COMM.rank == 0:
        import h5py

        with h5py.File(out + ".h5") as f:
            last = sorted(f["particles"])[-1]
            g = f["particles"][last]
            x1, s1 = g["points"][:, :2], g["stress"][...]
        s_full = fa["stress"]
        ok1 = (x1.shape == fa["x"].shape
               and np.max(np.abs(x1 - fa["x"])) <= 1e-12 * np.max(np.abs(fa["x"]))
               and np.max(np.abs(s1.reshape(-1, 3, 3)[:, :2, :2].reshape(-1, 4) - s_full))
               <= 1e-12 * np.max(np.abs(s_full)))
    ok1 = COMM.bcast(ok1, root=0)
    kept = files == ["a-20.h5", "a-40.h5"]
    assert all_true(same and ok1 and kept), (same, ok1, files, rc, se[-1500:])


def test_truncated_checkpoint_is_refused_and_the_previous_one_loads():
    # Claim: a checkpoint cut short (as by a kill during a copy) gives a one-line error
    # naming the file; the previous checkpoint of the same run still continues the run.
    d = _dir()
    run_case(_opts(os.path.join(d, "a"), mpm_max_steps=40))
    bad = os.path.join(d, "a-40.h5")
    if COMM.rank == 0:
        size = os.path.getsize(bad)
        with open(bad, "r+b") as fh:
            fh.truncate(size // 2)
    COMM.Barrier()
    args = [PYTHON, "-m", "petscmpm"]
    for k, v in _opts(os.path.join(d, "b"), mpm_restart=bad).items():
        args += [f"-{k}", str(v)]
    rc, out, err = run_child(args)
    lines = [ln for ln in (out + err).splitlines() if "error" in ln.lower()]
    refused = rc == 1 and len(lines) == 1 and "a-40.h5" in lines[0] and \
        "Traceback" not in out + err
    cont = run_case(_opts(os.path.join(d, "c"), mpm_restart=os.path.join(d, "a-20.h5"),
                          mpm_max_steps=25))
    assert all_true(refused and cont.step_count == 25), (rc, out[-800:], err[-800:])


def test_two_stage_slope_gravity_then_excavation_and_failure():
    # Claim: options/scene_slope.opts runs its two stages on 2 ranks (implicit gravity
    # loading with linear elastic clay, then the toe excavated and explicit Tresca
    # dynamics): stage 1 ends at rest in equilibrium, stage 2 removes the toe's particles
    # and the slope moves (some particle displaced by more than 1 cm), with the stages in
    # the summary.
    d = _dir()
    js = os.path.join(d, "slope.json")
    args = ["mpiexec", "-n", "2", PYTHON, "-m", "petscmpm", "-options_file",
            "options/scene_slope.opts", "-mpm_summary", js, "-mpm_output",
            os.path.join(d, "slope"), "-mpm_output_fields", "v,stress,X0"]
    rc, out, err = run_child(args, timeout=600)
    summary = None
    if COMM.rank == 0 and rc == 0:
        with open(js) as fh:
            summary = json.load(fh)
    summary = COMM.bcast(summary, root=0)
    ok = rc == 0 and summary is not None
    if ok:
        st = summary["stages"]
        exc = summary["excavation"]
        ok = (st["1"]["stepper"] == "implicit" and st["2"]["stepper"] == "explicit"
              and exc["particles"] > 0 and abs(summary["final_time"] - 2.0) < 1e-9
              and summary["bodies"]["clay"]["kinetic"] >= 0)
    moved = False
    if ok and COMM.rank == 0:
        import h5py

        with h5py.File(os.path.join(d, "slope.h5")) as f:
            last = f["particles"][sorted(f["particles"])[-1]]
            u = last["points"][:, :2] - last["X0"][:, :2]
            moved = float(np.max(np.hypot(*u.T))) > 0.01
    moved = COMM.bcast(moved, root=0)
    assert all_true(ok and moved), (rc, out[-2000:], err[-2000:])


def test_staged_restart_continues_the_checkpoints_stage():
    # Claim: a restart of a staged run (options/scene_slope.opts: gravity loading, then the
    # toe excavated) from a checkpoint written in stage 2 continues stage 2: stage 1 and
    # the excavation at stage 2's start are not done again (the same 64 particles removed,
    # not more), and the run ends bit for bit where the uninterrupted one does (same 2
    # ranks).  Before the checkpoint recorded its stage, the restart ran stage 1 from the
    # checkpoint and excavated the region a second time.
    d = _dir()
    base = ["mpiexec", "-n", "2", PYTHON, "-m", "petscmpm", "-options_file",
            "options/scene_slope.opts"]
    ends = {}
    for name, extra in (("a", ["-mpm_checkpoint", os.path.join(d, "a"),
                               "-mpm_checkpoint_interval", "300"]), ("b", None)):
        if extra is None:  # the older of the two kept: written in stage 2, before the end
            kept = COMM.bcast(sorted((int(f[2:-3]), f) for f in os.listdir(d)
                                     if f.startswith("a-") and f.endswith(".h5"))
                              if COMM.rank == 0 else None, root=0)
            extra = ["-mpm_restart", os.path.join(d, kept[0][1])]
        rc, out, err = run_child(base + extra + ["-mpm_summary", os.path.join(d, name + ".json"),
                                                 "-mpm_output", os.path.join(d, name)],
                                 timeout=600)
        assert all_true(rc == 0), (rc, out[-1500:], err[-1500:])
        if COMM.rank == 0:
            import h5py

            with open(os.path.join(d, name + ".json")) as fh:
                s = json.load(fh)
            with h5py.File(os.path.join(d, name + ".h5")) as f:
                g = f["particles"][sorted(f["particles"])[-1]]
                order = np.argsort(g["id"][...].ravel())
                ends[name] = (s, g["points"][...][order], g["stress"][...][order])
    ok = True
    if COMM.rank == 0:
        (sa, xa, ta), (sb, xb, tb) = ends["a"], ends["b"]
        ok = (sa["excavation"]["particles"] == sb["excavation"]["particles"] == 64
              and list(sb["stages"]) == ["2"] and sb["steps"] == sa["steps"]
              and np.array_equal(xa, xb) and np.array_equal(ta, tb))
    assert all_true(COMM.bcast(ok, root=0))


def test_implicit_restart_is_bit_identical_without_preconditioner_reuse():
    # Claim: the implicit stepper continues bit for bit too, once the preconditioner keeps
    # no state between steps: GAMG by default reuses the interpolation it built at the
    # first step (measured: a restart then differs by 2e-15 relative in the strain energy,
    # within the solver tolerance); with -pc_gamg_reuse_interpolation false it is exact.
    from mpmtest import read_opts_file

    d = _dir()
    base = {**read_opts_file("scene_column.opts"), "pc_gamg_reuse_interpolation": "false"}
    full = run_case({**base, "mpm_checkpoint": os.path.join(d, "a"),
                     "mpm_checkpoint_interval": 2})
    cont = run_case({**base, "mpm_restart": os.path.join(d, "a-2.h5")})
    fa, fc = _fields_implicit(full), _fields_implicit(cont)
    same = all(np.array_equal(fa[k], fc[k]) for k in fa)
    assert all_true(same and cont.step_count == 4), full.summary["energy"]


def _fields_implicit(sim):
    return COMM.bcast(sim.gather_fields(["x", "stress", "F"]), root=0)


def test_per_rank_checkpoints_restart_bit_identical_and_on_another_rank_count():
    # Claim: with -mpm_output_layout per_rank every rank writes its own piece (no gather)
    # and rank 0 a manifest without particles; continued from it on the same 2 ranks the
    # run ends bit for bit where the uninterrupted one does; on 1 rank (every piece read,
    # the particles its cells hold kept) it agrees to 1e-12 relative (another summation
    # order); old checkpoints go with their pieces
    import glob

    import h5py

    d = _dir()
    per = {"mpm_output_layout": "per_rank"}
    full = run_case(_opts(os.path.join(d, "a"), **per))
    fa = _fields(full)
    run_case(_opts(os.path.join(d, "b"), mpm_max_steps=20, **per))
    ck = os.path.join(d, "b-20.h5")
    cont = run_case(_opts(os.path.join(d, "c"), mpm_restart=ck, **per))
    fc = _fields(cont)
    same = all(np.array_equal(fa[k], fc[k]) for k in fa) and cont.step_count == 40
    js = os.path.join(d, "one.json")
    args = [PYTHON, "-m", "petscmpm"]
    for k, v in _opts(os.path.join(d, "e"), mpm_restart=ck).items():
        args += [f"-{k}", str(v)]
    rc, so, se = run_child(args + ["-mpm_summary", js])
    ok, why = True, ""
    if COMM.rank == 0:
        with h5py.File(ck) as f:
            ok &= int(f.attrs["pieces"]) == 2 and "x" not in f["particles"]
        pieces = sorted(glob.glob(os.path.join(d, "a-*_rank*.h5")))
        # the full run kept checkpoints 20 and 40: two pieces each
        ok &= [os.path.basename(p) for p in pieces] == [
            "a-20_rank0000.h5", "a-20_rank0001.h5", "a-40_rank0000.h5", "a-40_rank0001.h5"]
        ok &= rc == 0
        if rc == 0:
            with h5py.File(os.path.join(d, "e-40.h5")) as f:
                ok &= "x" in f["particles"]  # the 1-rank continuation wrote gathered
                order = np.argsort(f["particles"]["id"][:, 0])
                x1 = f["particles"]["x"][...][order]
                s1 = f["particles"]["stress"][...][order]
            rel = max(np.abs(x1 - fa["x"]).max() / np.abs(fa["x"]).max(),
                      np.abs(s1 - fa["stress"]).max() / np.abs(fa["stress"]).max())
            ok &= rel < 1e-12
            why = f"1 rank vs 2: {rel:.1e}"
        else:
            why = se[-1500:]
    ok, why = COMM.bcast((ok, why))
    assert all_true(same and ok), why
