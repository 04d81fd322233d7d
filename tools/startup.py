"""Start-up time of a warm run (numba cache present), per phase, from mpiexec's start.

    .venv/bin/python tools/startup.py [--runs 7] [--ranks 1]

Runs a tiny case (options/mms_vibration_2d.opts, 2 steps) ``--runs`` times under
``mpiexec -n RANKS`` and prints, for the median and the fastest run, the time from
launching mpiexec to the beginning of the first step (the issue-17 figure) and the
phases the run's summary reports (petscmpm.__main__ / Simulation._startup).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PHASES = ("interpreter", "petsc_init", "imports", "setup", "first_step")


def one(ranks, extra):
    with tempfile.TemporaryDirectory() as tmp:
        summ = os.path.join(tmp, "s.json")
        cmd = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file",
               "options/mms_vibration_2d.opts", "-mpm_max_steps", "2", "-mpm_final_time", "1",
               "-mpm_summary", summ, *extra]
        t0 = time.time()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if p.returncode:
            raise SystemExit(p.stdout + p.stderr)
        with open(summ) as fh:
            s = json.load(fh)["startup_s"]
    s["to_first_step"] = s["first_step_began_unix"] - t0
    return s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--ranks", type=int, default=1)
    a, extra = ap.parse_known_args(argv)
    one(a.ranks, extra)  # warm the numba cache
    runs = sorted((one(a.ranks, extra) for _ in range(a.runs)),
                  key=lambda s: s["to_first_step"])
    print(f"| run ({a.ranks} rank(s), {a.runs} runs) | mpiexec to first step [s] | "
          + " | ".join(f"{p} [s]" for p in PHASES) + " |")
    print("|---|---|" + "---|" * len(PHASES))
    for label, s in (("fastest", runs[0]), ("median", runs[len(runs) // 2])):
        print(f"| {label} | {s['to_first_step']:.3f} | "
              + " | ".join(f"{s[p]:.3f}" for p in PHASES) + " |")
    med = statistics.median(s["to_first_step"] for s in runs)
    print(f"\nmedian mpiexec-to-first-step {med:.3f} s over {a.runs} warm runs")


if __name__ == "__main__":
    main()
