"""petscmpm beside GeoTaichi's MPM on the same explicit 3D problem.

    .venv/bin/python tools/geotaichi_compare.py --install /tmp/gt   # once; never a dependency
    .venv/bin/python tools/geotaichi_compare.py --geotaichi-python /tmp/gt/bin/python \\
        --cells 20,40 --steps 100

GeoTaichi 0.2.6 (PyPI, 2024-07) declares Requires-Python "<=3.11", which pip reads as
<= 3.11.0 and so refuses Python 3.11.7, and pins shapely 1.8.0 (an sdist that needs the
GEOS library); ``--install`` puts the wheel in with --ignore-requires-python --no-deps and
its other pins (taichi 1.6.0, numpy 1.23.5, scipy 1.10.1, trimesh 3.20.1) beside a current
shapely wheel.  Its ``geotaichi`` package imports ``..src`` (outside the package), so the
driver imports the wheel's top-level ``src`` package directly (``from src import MPM``).

The problem: the unit elastic cube (E = 1e7 Pa, nu = 0.3, rho = 1000 kg/m^3) on rollers on
all six faces, falling under gravity (-z) from rest; linear shape functions, 2 x 2 x 2
particles a cell, explicit USL, FLIP (GeoTaichi alphaPIC = 0), no damping, the same fixed
time step (CFL 0.5 of the P-wave speed) and number of steps, one thread each (taichi
cpu_max_num_threads = 1).  Both report the particles' mean vertical displacement and the
time of the time loop.  GeoTaichi compiles its kernels inside the loop, so its time per
step is the difference of a run of 3 S and one of S steps; petscmpm's is its summary's
loop time (its kernels come from numba's cache) per step.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import peer_block  # tools/, beside this script
from peer_block import NU, RHO, E, G, time_step

DRIVER = r'''
import json, sys, time
import numpy as np
import taichi as ti
ti.init(arch=ti.cpu, cpu_max_num_threads=1, default_fp=ti.f64, default_ip=ti.i32,
        log_level=ti.ERROR)
from src import MPM
from src.utils.TypeDefination import vec3f

n, steps, dt = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
E, NU, RHO, G = %(E)r, %(NU)r, %(RHO)r, %(G)r
h = 1.0 / n
mpm = MPM(log=False)
mpm.set_configuration(log=False, domain=ti.Vector([1.0, 1.0, 1.0]),
                      gravity=vec3f([0.0, 0.0, -G]), background_damping=0.0, alphaPIC=0.0,
                      mapping="USL", shape_function="Linear")
# the loop runs while t <= SimulationTime: (steps - 1/2) dt gives `steps` steps
mpm.set_solver(log=False, solver={"Timestep": dt, "SimulationTime": (steps - 0.5) * dt,
                                  "SaveInterval": 1e9})
mpm.memory_allocate(log=False, memory={
    "max_material_number": 1, "max_particle_number": 8 * n**3,
    "max_constraint_number": {"max_velocity_constraint": 6 * (n + 1) ** 2}})
mpm.add_material(model="LinearElastic", material={
    "MaterialID": 1, "Density": RHO, "YoungModulus": E, "PossionRatio": NU})
mpm.add_element(element={"ElementType": "R8N3D", "ElementSize": ti.Vector([h, h, h])})
mpm.add_region(region={"Name": "block", "Type": "Rectangle",
                       "BoundingBoxPoint": ti.Vector([0.0, 0.0, 0.0]),
                       "BoundingBoxSize": ti.Vector([1.0, 1.0, 1.0]),
                       "zdirection": ti.Vector([0.0, 0.0, 1.0])})
mpm.add_body(body={"Template": {
    "RegionName": "block", "nParticlesPerCell": 2, "BodyID": 0, "MaterialID": 1,
    "ParticleStress": {"GravityField": False,
                       "InternalStress": ti.Vector([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
                       "Traction": {}},
    "InitialVelocity": ti.Vector([0.0, 0.0, 0.0]), "FixVelocity": ["Free", "Free", "Free"]}})
bcs = []
for a in range(3):  # rollers: the face's node layer, the normal component held at 0
    for lo in (0.0, 1.0 - 0.25 * h):
        start, end, v = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [None, None, None]
        start[a], end[a], v[a] = lo, lo + 0.25 * h, 0.0
        bcs.append({"BoundaryType": "VelocityConstraint", "Velocity": v,
                    "StartPoint": start, "EndPoint": end})
mpm.add_boundary_condition(boundary=bcs)
count = int(mpm.scene.particleNum[0])
x0 = mpm.scene.particle.x.to_numpy()[:count].copy()
t = time.perf_counter()
mpm.run()
t = time.perf_counter() - t
x1 = mpm.scene.particle.x.to_numpy()[:count]
print("GT_RESULT " + json.dumps({"particles": count, "loop_s": t,
                                 "steps": int(mpm.sims.current_step),
                                 "mean_uz": float(np.mean(x1[:, 2] - x0[:, 2]))}))
'''


def run_geotaichi(python, n, steps, work):
    """One GeoTaichi run in ``work`` (its OutputData goes there): the result line."""
    path = os.path.join(work, "driver.py")
    with open(path, "w") as fh:
        fh.write(DRIVER % {"E": E, "NU": NU, "RHO": RHO, "G": G})
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.run([python, path, str(n), str(steps), repr(time_step(1.0 / n))],
                       cwd=work, capture_output=True, text=True, env=env)
    for line in p.stdout.splitlines():
        if line.startswith("GT_RESULT "):
            return json.loads(line.split(" ", 1)[1])
    raise SystemExit(f"GeoTaichi run failed (n = {n}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")


def run_petscmpm(n, steps, work):
    """petscmpm on the 3D block (tools/peer_block.py)."""
    return peer_block.run_petscmpm(n, steps, work, 3)


def install(prefix):
    """The GeoTaichi 0.2.6 environment described in the module docstring."""
    pip = os.path.join(prefix, "bin", "pip")
    subprocess.run([sys.executable, "-m", "venv", prefix], check=True)
    subprocess.run([pip, "install", "--ignore-requires-python", "--no-deps",
                    "geotaichi==0.2.6"], check=True)
    subprocess.run([pip, "install", "taichi==1.6.0", "numpy==1.23.5", "scipy==1.10.1",
                    "trimesh==3.20.1", "shapely", "rtree", "psutil", "pynvml"], check=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--geotaichi-python", default="/tmp/gt/bin/python")
    ap.add_argument("--install", metavar="PREFIX", help="create the GeoTaichi venv and stop")
    ap.add_argument("--cells", default="20,40")
    ap.add_argument("--steps", type=int, default=100)
    a = ap.parse_args(argv)
    if a.install:
        return install(a.install)
    print("| cells | particles | steps | GeoTaichi s/step | petscmpm s/step | GeoTaichi "
          "particle-steps/s | petscmpm particle-steps/s | speed-up | mean u_z GeoTaichi | "
          "mean u_z petscmpm | relative difference |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in (int(c) for c in a.cells.split(",")):
        with tempfile.TemporaryDirectory() as work:
            short = run_geotaichi(a.geotaichi_python, n, a.steps, work)
            full = run_geotaichi(a.geotaichi_python, n, 3 * a.steps, work)
            p = run_petscmpm(n, 3 * a.steps, work)
        gt_step = (full["loop_s"] - short["loop_s"]) / (full["steps"] - short["steps"])
        rg = full["particles"] / gt_step
        rp = p["particles"] / p["per_step"]
        diff = abs(full["mean_uz"] - p["mean_u"]) / max(abs(p["mean_u"]), 1e-300)
        print(f"| {n}^3 | {p['particles']} | {p['steps']} ({full['steps']}) | {gt_step:.4g} | "
              f"{p['per_step']:.4g} | {rg:.3g} | {rp:.3g} | {rp / rg:.2f} | "
              f"{full['mean_uz']:.6e} | {p['mean_u']:.6e} | {diff:.1e} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
