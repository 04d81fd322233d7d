"""Phase timers: a PETSc log stage per phase (visible in -log_view) plus a wall-clock tally
that starts after the first step, so JIT compilation and cache loading are excluded."""

from __future__ import annotations

import contextlib
import time

from petsc4py import PETSc

PHASES = ("Shape", "Filter", "P2G", "Grid update", "G2P", "Material", "Migration", "Balance",
          "Output")


class PhaseTimers:
    def __init__(self):
        self.stages = {name: PETSc.Log.Stage(name) for name in PHASES}
        self.seconds = dict.fromkeys(PHASES, 0.0)
        self.counting = False

    @contextlib.contextmanager
    def __call__(self, name):
        stage = self.stages[name]
        stage.push()
        t0 = time.perf_counter()
        try:
            yield
        finally:
            if self.counting:
                self.seconds[name] += time.perf_counter() - t0
            stage.pop()
