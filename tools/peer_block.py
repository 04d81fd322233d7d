"""The falling elastic block both peer comparisons run in petscmpm (tools/kratos_compare.py
in 2D, tools/geotaichi_compare.py in 3D): the unit block (E = 1e7 Pa, nu = 0.3, rho = 1000
kg/m^3) on rollers on every face, falling under gravity from rest; linear shapes, 2
particles a direction a cell, explicit USL FLIP, the fixed time step below."""

from __future__ import annotations

import json
import math
import os
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
E, NU, RHO, G = 1e7, 0.3, 1000.0, 9.81


def time_step(h):
    """CFL 0.5 of the P-wave speed c = sqrt((lambda + 2 mu) / rho) (petscmpm's -mpm_cfl 0.5
    without the velocity term)."""
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    mu = E / (2 * (1 + NU))
    return 0.5 * h / math.sqrt((lam + 2 * mu) / RHO)


def run_petscmpm(n, steps, work, dim):
    """petscmpm on the block with n cells a side: particles, steps, loop time per step (the
    summary's loop time over steps - 1: the first step's set-up left out) and the
    particles' mean vertical displacement (first and last output)."""
    h = 1.0 / n
    summ = os.path.join(work, "s.json")
    out = os.path.join(work, "p")
    gravity = ",".join(["0"] * (dim - 1) + [repr(-G)])
    cmd = [os.path.join(ROOT, ".venv", "bin", "python"), "-m", "petscmpm", "-mpm_case",
           "elastic_block", "-mpm_dim", str(dim), "-mpm_material", "linear_elastic",
           "-mpm_ppc", "2", "-mpm_shape", "linear", "-mpm_h", repr(h),
           "-block_velocity", "0", "-mpm_gravity", gravity, "-mpm_dt", repr(time_step(h)),
           "-mpm_max_steps", str(steps), "-mpm_final_time", "1e9", "-mpm_E", repr(E),
           "-mpm_nu", repr(NU), "-mpm_density", repr(RHO), "-mpm_summary", summ,
           "-mpm_output", out, "-mpm_output_fields", "v"]  # first and last step
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(p.stdout + p.stderr)
    import h5py
    import numpy as np

    with open(summ) as fh:
        s = json.load(fh)
    with h5py.File(out + ".h5", "r") as f:
        snaps = sorted(f["particles"])
        first = f["particles"][snaps[0]]["points"][:, dim - 1]
        last = f["particles"][snaps[-1]]["points"][:, dim - 1]
        u = float(np.mean(last) - np.mean(first))
    per_step = s["loop_time_s"] / max(1, s["steps"] - 1)
    return {"particles": s["particles"], "per_step": per_step, "steps": s["steps"],
            "mean_u": u}
