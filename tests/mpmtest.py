"""Helpers for tests that run under mpiexec -n 2: in-process runs and collective asserts."""

from __future__ import annotations

import contextlib
import gc
import os
import subprocess
import sys

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from petscmpm.options import OptionReader
from petscmpm.simulation import Simulation

COMM = MPI.COMM_WORLD
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def read_opts_file(name):
    """Options of options/NAME.opts as a dict (comments dropped)."""
    out = {}
    with open(os.path.join(ROOT, "options", name)) as fh:
        for line in fh:
            line = line.split("#", 1)[0].split()
            if line:
                out[line[0].lstrip("-")] = line[1] if len(line) > 1 else ""
    return out


@contextlib.contextmanager
def options(values):
    """Put ``values`` into PETSc's options database for the duration of the block."""
    db = PETSc.Options()
    for k, v in values.items():
        db.setValue(k, str(v))
    try:
        yield db
    finally:
        for k in values:
            db.delValue(k)


def collect():
    """Collect garbage on every rank at the same point: PETSc objects of earlier runs in
    reference cycles are destroyed collectively here, not whenever each rank's GC runs."""
    gc.collect()


def make_sim(values, comm=None):
    collect()
    with options(values) as db:
        return Simulation(OptionReader(db), comm=comm)


def run_case(values, comm=None):
    """Build and run a simulation from an option dict; returns it (summary in .summary).

    The options stay in the database during the run: PETSc solvers read some of theirs
    (-snes_mf, ...) only when they are set up at the first solve."""
    collect()
    with options(values) as db:
        sim = Simulation(OptionReader(db), comm=comm)
        sim.run()
    return sim


def rank_difference(opts, names):
    """Largest relative difference, field by field, between the particles ``names`` of a
    run on every rank and the same run on rank 0 alone (the same value on every rank)."""
    f2 = run_case(opts).gather_fields(names)
    worst = 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(names)
        worst = max(np.abs(f1[k] - f2[k]).max() / max(np.abs(f1[k]).max(), 1e-300)
                    for k in names)
    return COMM.bcast(worst)


def all_true(flag) -> bool:
    """Collective logical AND, so that every rank asserts the same thing."""
    return bool(COMM.allreduce(bool(flag), op=MPI.LAND))


def fitted_rate(h, err):
    """Least-squares slope of log(err) against log(h)."""
    return float(np.polyfit(np.log(h), np.log(err), 1)[0])


def newton_rates(history, min_its, floor=1e-12):
    """Per implicit step with >= ``min_its`` Newton iterations, the rate
    p = log(r_{k+1}/r_k) / log(r_k/r_{k-1}) of its last three residuals above the round-off
    floor (``floor`` r_0)."""
    rates = []
    for h in history:
        r = np.array(h["residuals"])
        r = r[r >= floor * r[0]]
        if h["newton"] >= min_its and r.size >= 3:
            rates.append(float(np.log(r[-1] / r[-2]) / np.log(r[-2] / r[-3])))
    return rates


def clean_env():
    """Environment for a child MPI job started from inside an mpiexec'd process."""
    drop = ("PMI_", "PMIX_", "MPIR_", "HYDRA_", "MPICH_", "MPI_")
    return {k: v for k, v in os.environ.items() if not k.startswith(drop)}


def run_child(args, timeout=300, env=None):
    """Run a command on rank 0 only (no MPI inheritance); result broadcast to all ranks.
    ``env`` adds variables to the clean environment."""
    res = None
    if COMM.rank == 0:
        p = subprocess.run(args, capture_output=True, text=True, timeout=timeout,
                           env={**clean_env(), **(env or {})}, cwd=ROOT)
        res = (p.returncode, p.stdout, p.stderr)
    return COMM.bcast(res, root=0)


PYTHON = sys.executable
