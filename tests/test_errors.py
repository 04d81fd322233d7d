"""Bad input and blow-ups: a one-line error naming the option / particle, and no traceback."""

from __future__ import annotations

import pytest
from mpmtest import PYTHON, all_true, run_child

CASE = ["-options_file", "options/mms_vibration_1d.opts", "-mpm_monitor", "0"]


def _run(extra, ranks=1):
    cmd = [PYTHON, "-m", "petscmpm", *CASE, *extra]
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks), *cmd]
    return run_child(cmd)


def _assert_one_error_line(rc, out, err, expect):
    """Exit code 1, exactly one line with 'error' — 'petscmpm: error: ...' containing
    ``expect`` — and no traceback."""
    lines = [ln for ln in (out + err).splitlines() if "error" in ln.lower()]
    ok = (rc == 1 and len(lines) == 1 and lines[0].startswith("petscmpm: error:")
          and expect in lines[0] and "Traceback" not in out + err)
    assert all_true(ok), (rc, out[-2000:], err[-2000:])


@pytest.mark.parametrize("extra,ranks,expect", [
    (["-mpm_shap", "linear"], 1, "option -mpm_shap linear: unknown option"),
    (["-mpm_shape", "quadratic"], 1, "option -mpm_shape: value 'quadratic' is not allowed; "
     "allowed: bspline2|bspline3|cpdi1|cpdi2|cpgimp|cpgimp_stretch|ddmp|linear|ugimp"),
    (["-mpm_h", "-0.1"], 1, "option -mpm_h: value '-0.1' is not allowed"),
    (["-mpm_h", "0.3"], 1, "option -mpm_h: value 0.3 is not allowed; the domain"),
    (["-mpm_cfl", "abc"], 1, "option -mpm_cfl: value 'abc' is not allowed; allowed: a real"),
    (["-mpm_dt", "1e-3"], 2, "option -mpm_cfl 0.4: not used by this run"),
    (["-snes_type", "newtonls"], 1, "option -snes_type newtonls: not used by this run"),
    (["-mpm_imls_order", "1"], 1, "option -mpm_imls_order 1: not used by this run"),
    (["-mpm_material", "tresca"], 1, "option -mpm_material: value 'tresca' is not allowed "
     "with -mpm_dim 1"),
    (["-mpm_dim", "2", "-mpm_material", "tresca", "-mpm_stepper", "implicit",
      "-mpm_tresca_beta", "0.1"], 1,
     "option -mpm_tresca_beta: value 0.1 is not allowed with -mpm_stepper implicit"),
    (["-mpm_dim", "2", "-mpm_material", "tresca", "-mpm_tresca_xi95", "0.1"], 1,
     "option -mpm_tresca_xi95 0.1: not used by this run"),
    (["-mpm_projection", "imls", "-mpm_stepper", "genalpha"], 1,
     "option -mpm_projection: value 'imls' is not allowed with -mpm_stepper genalpha"),
    (["-mms_amplitude", "0", "-mpm_gravity", "-1000", "-mpm_bc_xmin", "free"], 2,
     "left the grid at step"),
    # linear MPM + XPIC at A = 0.1 inverts a particle (J < 0) while velocities stay finite
    (["-mms_amplitude", "0.1", "-mpm_h", "0.03125", "-mpm_velocity_update", "xpic"], 2,
     "has a non-finite stress (J <= 0?) at step"),
])
def test_bad_input_gives_one_named_line_and_no_traceback(extra, ranks, expect):
    # Claim: every such run stops with exit code 1 and exactly one 'petscmpm: error:' line
    # that names the option (or the particle and step), on 1 and on 2 ranks.
    _assert_one_error_line(*_run(extra, ranks), expect)


def test_help_lists_every_option_with_default():
    rc, out, err = _run(["-help"])
    ok = (rc == 0 and "-mpm_shape <linear>" in out
          and "0.0001 (mms_vibration), 1.0 (mms_vortex)>" in out)
    assert all_true(ok), (rc, out[-3000:], err[-2000:])


def test_options_reference_in_docs_is_current():
    # Claim: docs/options.md is exactly what the option declarations generate.
    import os

    from mpmtest import ROOT
    from petsc4py import PETSc

    from petscmpm.catalog import declare_all, markdown
    from petscmpm.options import OptionReader

    with open(os.path.join(ROOT, "docs", "options.md")) as fh:
        on_disk = fh.read()
    assert all_true(on_disk == markdown(declare_all(OptionReader(PETSc.Options()))))


def test_a_failed_run_still_writes_its_summary_and_progress_has_an_eta():
    # Claim: a run that blows up (a particle leaves the grid at a given step) writes its
    # summary with status 'failed', the reason and the step; a finished run says
    # 'finished'; the progress line shows the share of the final time done and an ETA.
    import json
    import os
    import tempfile

    from mpmtest import COMM

    d = COMM.bcast(tempfile.mkdtemp() if COMM.rank == 0 else None, root=0)
    bad = os.path.join(d, "bad.json")
    rc, out, err = _run(["-mms_amplitude", "0", "-mpm_gravity", "-1000", "-mpm_bc_xmin",
                         "free", "-mpm_summary", bad], 2)
    good = os.path.join(d, "good.json")
    rc2, out2, err2 = _run(["-mpm_summary", good, "-mpm_monitor", "10"], 2)
    ok = rc == 1 and rc2 == 0 and "%)" in out2 and "ETA" in out2
    if COMM.rank == 0 and ok:
        with open(bad) as fh:
            b = json.load(fh)
        with open(good) as fh:
            g = json.load(fh)
        ok = (b["status"] == "failed" and "left the grid at step" in b["reason"]
              and b["steps"] > 0 and g["status"] == "finished")
    assert all_true(COMM.bcast(ok, root=0)), (rc, out[-1500:], err[-800:], out2[-800:])


def test_a_signal_stops_the_run_at_a_step_with_summary_and_checkpoint():
    # Claim: SIGTERM to a 2-rank run (mpiexec forwards it) stops it at the next step
    # boundary on both ranks, which then end with MPI_Abort(143 = 128 + SIGTERM) so that
    # MPICH's mpiexec exits 143 (with normal exits or death by the signal it reported 0
    # or 15 at random; one process alone exits 143): the summary says
    # 'interrupted' with the step, the checkpoint of that step is readable, the output is
    # marked incomplete (HDF5 attribute, XDMF comment) and still readable, and
    # -mpm_monitor_seconds printed progress lines by wall time.
    import json
    import os
    import signal
    import subprocess
    import tempfile
    import time

    from mpmtest import COMM, ROOT, clean_env

    ok, info = False, ""
    if COMM.rank == 0:
        d = tempfile.mkdtemp()
        js, ck = os.path.join(d, "s.json"), os.path.join(d, "ck")
        cmd = ["mpiexec", "-n", "2", PYTHON, "-m", "petscmpm", *CASE, "-mpm_final_time",
               "1e3", "-mpm_monitor_seconds", "0.2", "-mpm_summary", js, "-mpm_checkpoint",
               ck, "-mpm_checkpoint_interval", "100000", "-mpm_output", os.path.join(d, "o"),
               "-mpm_output_interval", "50"]
        p = subprocess.Popen(cmd, cwd=ROOT, env=clean_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        lines = []
        t0 = time.time()
        while len([s for s in lines if s.startswith("step")]) < 2 and time.time() - t0 < 120:
            lines.append(p.stdout.readline())
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=120)
        s = json.load(open(js)) if os.path.exists(js) else {}
        n = s.get("steps", -1)
        import h5py

        path = f"{ck}-{n}.h5"
        readable = os.path.exists(path) and "particles" in h5py.File(path, "r")
        with h5py.File(os.path.join(d, "o.h5"), "r") as f:
            marked = f.attrs["complete"] == 0 and "interrupted" in str(f.attrs["status"])
            outputs = len(f["particles"])
        with open(os.path.join(d, "o.xdmf")) as fh:
            marked &= "incomplete output (interrupted" in fh.read()
        ok = (p.returncode == 143 and s.get("status") == "interrupted"
              and f"at step {n}" in s.get("reason", "") and readable and marked
              and outputs >= 1 and len([x for x in lines if "ETA" in x]) >= 2)
        info = ("".join(lines[-3:]) + out[-500:] + err[-500:], p.returncode, s.get("status"),
                path)
    assert all_true(COMM.bcast(ok, root=0)), info


BAD_FILES = {"self.opts": b"-options_file {tmp}/self.opts\n-mpm_h 0.1\n",
             "bom.opts": b"\xef\xbb\xbf-mpm_h 0.1\n", "next.opts": b"-mpm_h\n0.1\n",
             "nul.opts": b"-mpm_h 0.1\0\n", "latin.opts": b"-mpm_output caf\xe9\n",
             "quote.opts": b'-mpm_output "x\n'}


@pytest.mark.parametrize("extra,ranks,expect", [
    (["-options_file", "{tmp}/self.opts"], 2, "includes itself"),
    (["-options_file", "{tmp}/bom.opts"], 1, "byte-order mark"),
    (["-options_file", "{tmp}/next.opts"], 2, "line 2 starts with '0.1'"),
    (["-options_file", "{tmp}/nul.opts"], 1, "not a text file"),
    (["-options_file", "{tmp}/latin.opts"], 1, "line 1 is not UTF-8"),
    (["-options_file", "{tmp}/quote.opts"], 1, "unterminated quote"),
    (["-options_file", "{tmp}"], 2, "is a directory"),
    (["-options_file", "{tmp}/missing.opts"], 1, "no such file"),
    (["--mpm_h", "1"], 2, "option --mpm_h: not allowed; PETSc options take one dash"),
    (["stray"], 1, "value 'stray' is not allowed"),
    (["-log_veiw"], 2, "option -log_veiw: unknown option; did you mean -log_view?"),
    (["-mpm_shapee", "cpdi1"], 1, "did you mean -mpm_shape?"),
    (["-mpm_ouptut", "x", "-mpm_cfll", "0.5"], 2,
     "did you mean -mpm_cfl?; option -mpm_ouptut x: unknown option; did you mean -mpm_output?"),
    (["-mpm_h", "0.5", "-mpm_shape", "bspline3"], 2, "option -mpm_h: value 0.5 is not allowed "
     "on 2 ranks"),
    (["-mpm_output", "/proc/petscmpm/x"], 2, "option -mpm_output: value '/proc/petscmpm/x' is "
     "not allowed; it cannot be written"),
    (["-mpm_summary", "{tmp}"], 2, "it cannot be written (it is a directory)"),
    (["-mpm_output", "{tmp}/o", "-mpm_output_fields", "v,v"], 2, "'v' is named twice"),
    (["-mpm_output", "{tmp}/o", "-mpm_output_fields", "id"], 1, "'id' is written always"),
    (["-mpm_output_interval", "5"], 1, "option -mpm_output_interval 5: not used by this run"),
    (["-mpm_h", "1e-9"], 2, "option -mpm_h: value 1e-09 is not allowed; 1e+09 grid nodes"),
    (["-mpm_E", "1e300"], 2, "option -mpm_final_time: value 0.02 is not allowed; at dt ="),
    (["-mpm_mass_tol", "1e30"], 2, "option -mpm_mass_tol: value 1e+30 is not allowed; it "
     "leaves no grid node active"),
])
def test_hostile_input_is_one_line_on_every_rank_count(extra, ranks, expect):
    # Claim (issue 19's classes): bad options files, words PETSc would ignore, typos (with
    # the nearest known name), a grid too small for the ranks, unwritable outputs and
    # meaningless output options all stop with exit code 1 and one 'petscmpm: error:' line
    # printed once, without a traceback or a hang (run_child's timeout).
    import os
    import tempfile

    from mpmtest import COMM

    tmp = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-bad-") if COMM.rank == 0 else None)
    if COMM.rank == 0:
        for name, data in BAD_FILES.items():
            with open(os.path.join(tmp, name), "wb") as fh:
                fh.write(data.replace(b"{tmp}", tmp.encode()))
    _assert_one_error_line(*_run([w.replace("{tmp}", tmp) for w in extra], ranks), expect)


def test_quasi_static_steps_refuse_a_time_step():
    # Claim: the quasi-static implicit stepper takes its steps from -mpm_load_steps, so
    # -mpm_dt there is an unused-option error, not silently ignored.
    cmd = [PYTHON, "-m", "petscmpm", "-options_file", "options/column_large_strain.opts",
           "-mpm_dt", "0.1"]
    _assert_one_error_line(*run_child(cmd), "option -mpm_dt 0.1: not used by this run")


@pytest.mark.parametrize("extra,ranks,expect", [
    (["-snes_rtoll", "1e-8"], 2, "option -snes_rtoll 1e-8: unknown or unused by this run's "
     "solver; did you mean -snes_rtol?"),
    (["-ksp_typo", "gmres"], 1, "option -ksp_typo gmres: unknown or unused by this run's "
     "solver; did you mean -ksp_type?"),
    (["-pc_type", "nonsense"], 2, "PETSc refused the solver options (-ksp_type cg -pc_type "
     "nonsense"),
    (["-ksp_rtol", "abc"], 1, "error 63 (argument out of range)"),
    (["-snes_max_it", "-5"], 2, "-snes_max_it -5"),
])
def test_solver_options_of_the_implicit_stepper(extra, ranks, expect):
    # Claim: the implicit stepper's PETSc options are checked like petscmpm's own: a typo
    # (never read by SNES/KSP/PC in the first solve) and a value PETSc refuses are one-line
    # errors with a nonzero exit on 1 and 2 ranks.
    cmd = [PYTHON, "-m", "petscmpm", "-options_file", "options/column_large_strain.opts",
           "-mpm_final_time", "0.2", *extra]
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks), *cmd]
    _assert_one_error_line(*run_child(cmd), expect)


def test_a_fixed_step_beyond_the_courant_limit_stops_at_once():
    # Claim: a fixed -mpm_dt 200x the wave's Courant limit stops in the first step with
    # the Courant number, the particle and what to reduce, on 2 ranks.
    cmd = ["mpiexec", "-n", "2", PYTHON, "-m", "petscmpm", "-options_file",
           "options/wave_1d.opts", "-mpm_dt", "1e-3"]
    _assert_one_error_line(*run_child(cmd), "CFL violated: dt (c + |v|)/h = 10.1 > 1 at "
                           "step 0")


@pytest.mark.parametrize("opts,extra,ranks,expect", [
    ("vertical_cut", ["-mpm_gravity", "0,-9.81"], 2, "option -mpm_gravity 0,-9.81: not used "
     "by this run"),
    ("vertical_cut", ["-cut_height", "1e-3"], 2, "option -cut_height 1e-3, -cut_width 2 "
     "(with -mpm_h 0.0625): the domain of case vertical_cut is not allowed"),
    ("column_self_weight", ["-column_width", "0.1"], 1, "option -column_height 1, "
     "-column_width 0.1 (with -mpm_h 0.0625): the domain of case column"),
    ("colliding_disks", ["-disks_radius", "1e-6"], 2, "option -disks_radius 1e-6 (with "
     "-mpm_h 0.05): the region of case colliding_disks is not allowed"),
])
def test_case_options_are_blamed_for_their_domain(opts, extra, ranks, expect):
    # Claim: a domain or region that does not fit the grid names the case's options that
    # set it (not -mpm_h alone), and -mpm_gravity on top of the vertical cut's own ramped
    # weight is refused (it doubled the load), on 1 and 2 ranks.
    cmd = [PYTHON, "-m", "petscmpm", "-options_file", f"options/{opts}.opts", *extra]
    if ranks > 1:
        cmd = ["mpiexec", "-n", str(ranks), *cmd]
    _assert_one_error_line(*run_child(cmd), expect)


def test_a_broken_plugin_breaks_only_the_runs_that_choose_it():
    # Claim: an installed package whose petscmpm entry point cannot be imported does not
    # break other runs (plugins load when chosen); choosing it is a one-line error naming
    # the option, the plugin and the import error, and -help lists it as a note.
    import os
    import tempfile

    from mpmtest import COMM

    d = tempfile.mkdtemp() if COMM.rank == 0 else None
    if COMM.rank == 0:
        info = os.path.join(d, "broken_mpm_plugin-0.1.dist-info")
        os.makedirs(info)
        with open(os.path.join(info, "METADATA"), "w") as fh:
            fh.write("Metadata-Version: 2.1\nName: broken-mpm-plugin\nVersion: 0.1\n")
        with open(os.path.join(info, "entry_points.txt"), "w") as fh:
            fh.write("[petscmpm.shapes]\nbroken = no_such_module_xyz:Shape\n")
    d = COMM.bcast(d, root=0)
    env = {"PYTHONPATH": d}
    rc, out, err = run_child([PYTHON, "-m", "petscmpm", *CASE, "-mpm_final_time", "1e-3"],
                             env=env)
    assert all_true(rc == 0 and "done" in out), (rc, out[-500:], err[-500:])
    _assert_one_error_line(*run_child([PYTHON, "-m", "petscmpm", *CASE, "-mpm_shape",
                                       "broken"], env=env),
                           "option -mpm_shape: value 'broken' is not allowed; its plugin "
                           "no_such_module_xyz:Shape cannot be loaded (ModuleNotFoundError")
    rc, out, err = run_child([PYTHON, "-m", "petscmpm", "-help"], env=env)
    assert all_true(rc == 0 and "petscmpm: note: option -mpm_shape: value 'broken'" in out)


def test_sigint_on_one_process_exits_130_with_summary():
    # Claim: one process (no mpiexec) stopped by SIGINT writes its summary with status
    # 'interrupted' and exits 130 = 128 + SIGINT.
    import json
    import os
    import signal
    import subprocess
    import tempfile
    import time

    from mpmtest import COMM, ROOT, clean_env

    ok, info = False, ""
    if COMM.rank == 0:
        js = os.path.join(tempfile.mkdtemp(), "s.json")
        p = subprocess.Popen([PYTHON, "-m", "petscmpm", *CASE, "-mpm_final_time", "1e3",
                              "-mpm_monitor_seconds", "0.2", "-mpm_summary", js], cwd=ROOT,
                             env=clean_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
        t0 = time.time()
        while not p.stdout.readline().startswith("step") and time.time() - t0 < 120:
            pass
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
        s = json.load(open(js)) if os.path.exists(js) else {}
        ok = p.returncode == 130 and s.get("status") == "interrupted"
        info = (p.returncode, s.get("status"), err[-500:])
    assert all_true(COMM.bcast(ok, root=0)), COMM.bcast(info, root=0)
