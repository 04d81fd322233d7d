"""A run as a sequence of stages: options files applied in turn on top of the base options.

    mpiexec -n 2 python -m petscmpm -options_file options/scene_slope.opts   (-mpm_stages a,b)
    mpiexec -n 2 python -m petscmpm.stages options/base.opts a.opts b.opts

Stage i runs with the base options plus the options of its own file (paths relative to the
base options file), starting from the state and the time the previous stage ended with;
the state passes through the checkpoint code (``io.checkpoint.collect`` / ``restore``), so
a stage may change the stepper, a body's material (the stress and the common history kept,
the new model's own history initialised), gravity, boundary conditions, the excavation and
the final time.  The typical use: stage 1 gravity loading with the implicit quasi-static
stepper and a drained material, stage 2 explicit dynamics with the undrained one.

A restart (``-mpm_restart``) of a staged run continues the stage its checkpoint was
written in (the checkpoint records it) and runs the later ones; earlier stages are not
run again.  An option counts as unused only if no stage reads it; a name no part of
petscmpm knows is refused when the stage that carries it starts.  The summary holds the
final state and ``stages.<i>.{options, steps, wall_s, final_time}``.
"""

from __future__ import annotations

import json
import os
import sys
import time as wallclock

from petscmpm.errors import UserError


def read_options_file(path, option="mpm_stages"):
    """(name, value) pairs of a PETSc options file ('-name value', '#' comments)."""
    if not os.path.isfile(path):
        raise UserError(f"option -{option}: value {path!r} is not allowed; no such options file")
    out = []
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            words = line.split("#", 1)[0].split()
            if not words:
                continue
            if not words[0].startswith("-") or len(words) > 2:
                raise UserError(f"option -{option}: {path}:{lineno}: expected '-name [value]', "
                                f"got {line.strip()!r}")
            out.append((words[0][1:], words[1] if len(words) > 1 else ""))
    return out


def stage_files(reader, base_dir):
    """The stage files of -mpm_stages, resolved relative to the base options file."""
    reader.used.add("mpm_stages")
    raw = reader.database.getString("mpm_stages", "")
    files = [s for s in raw.replace(" ", "").split(",") if s]
    if not files:
        raise UserError("option -mpm_stages: value '' is not allowed; give comma-separated "
                        "options files")
    return [f if os.path.isabs(f) else os.path.join(base_dir, f) for f in files]


def run_stages(reader, files, comm=None):
    """Run every stage; returns the combined summary.  Collective."""
    from petscmpm.simulation import Simulation

    db = reader.database
    base = dict(db.getAll())
    state, sim, stages = None, None, []
    first = _restart_stage(base.get("mpm_restart", ""), len(files), comm)
    for i, path in enumerate(files):
        if i < first:  # a restart continues the stage its checkpoint was written in
            continue
        opts = read_options_file(path)
        for name in list(db.getAll()):  # back to the base options, then this stage's
            if name not in base:
                db.delValue(name)
        for name, value in base.items():
            db.setValue(name, value)
        for name, value in opts:
            if name in ("mpm_stages", "options_file"):
                raise UserError(f"option -mpm_stages: {path}: a stage file may not set "
                                f"-{name}")
            db.setValue(name, value)
        reader.stage_mode = "last" if i == len(files) - 1 else "early"
        t0 = wallclock.perf_counter()
        sim = Simulation(reader, comm=comm, handoff=state)
        if sim.h != (stages[0]["h"] if stages else sim.h):
            raise UserError(f"option -mpm_h: value {sim.h!r} is not allowed in stage {i + 1}; "
                            "every stage runs on the grid of the first")
        sim.log(f"petscmpm: stage {i + 1}/{len(files)} ({os.path.basename(path)}) from "
                f"t = {sim.time:.6g} s, step {sim.step_count}")
        steps0 = sim.step_count
        sim.run_state["stage"] = i + 1  # kept by the checkpoints of this stage
        sim.run()
        stages.append({"stage": i + 1, "options": os.path.basename(path),
                       "steps": sim.step_count - steps0,
                       "wall_s": wallclock.perf_counter() - t0, "final_time": sim.time,
                       "stepper": sim.stepper.name, "material": sim.material.name, "h": sim.h})
        if i < len(files) - 1:
            from petscmpm.io import checkpoint

            state = checkpoint.collect(sim)  # on rank 0, which restores it to all
    summary = dict(sim.summary)
    summary["stages"] = {str(s["stage"]): s for s in stages}
    if sim.summary_file and sim.mpi.rank == 0:
        with open(sim.summary_file, "w") as fh:
            json.dump(summary, fh, indent=2)
    return summary


def _restart_stage(path, count, comm):
    """The index (from 0) of the stage a restart from checkpoint ``path`` continues: the
    one it was written in (earlier stages are not run again: their transitions, such as a
    stage's excavation, happened before it).  0 without a restart.  Collective."""
    if not path:
        return 0
    from petsc4py import PETSc

    from petscmpm.io import checkpoint

    mpi = (comm or PETSc.COMM_WORLD).tompi4py()
    stage = int(checkpoint.run_scalars(path, mpi).get("stage", 1))
    if not 1 <= stage <= count:
        raise UserError(f"option -mpm_restart: value {path!r} is not allowed; it was written "
                        f"in stage {stage} and this run has {count} stage(s)")
    return stage - 1


def main(argv=None) -> int:
    """python -m petscmpm.stages BASE.opts STAGE1.opts STAGE2.opts ... [-option value ...]"""
    argv = list(sys.argv if argv is None else argv)
    files = [a for a in argv[1:] if a.endswith(".opts")]
    rest = [a for a in argv[1:] if not a.endswith(".opts")]
    if len(files) < 2:
        sys.stderr.write("usage: python -m petscmpm.stages BASE.opts STAGE1.opts [STAGE2.opts "
                         "...] [-option value ...]\n")
        return 2
    base, stage_list = files[0], files[1:]
    from petscmpm.__main__ import main as run_main

    joined = ",".join(os.path.relpath(os.path.abspath(f), os.path.dirname(os.path.abspath(base)))
                      for f in stage_list)
    return run_main([argv[0], "-options_file", base, *rest, "-mpm_stages", joined])


if __name__ == "__main__":
    sys.exit(main())
