"""petscmpm beside Kratos Multiphysics' MPM application on the same explicit problem.

    python3 -m venv /tmp/kratos && /tmp/kratos/bin/pip install KratosMultiphysics \\
        KratosMPMApplication numpy                                   # once; never a dependency
    .venv/bin/python tools/kratos_compare.py --kratos-python /tmp/kratos/bin/python \\
        --cells 50,100,200 --steps 200
    .venv/bin/python tools/kratos_compare.py --problem column --cells 64,128,256

The problem: a unit elastic block (E = 1e7 Pa, nu = 0.3, rho = 1000 kg/m^3, plane strain)
on rollers on all four faces, falling under gravity from rest; linear MPM (Kratos:
MPMUpdatedLagrangian2D4N material points on an Element2D4N grid), 2 x 2 material points a
cell, explicit USL with the forward-Euler scheme (the symplectic update petscmpm uses), the
same fixed time step (CFL 0.5 of the P-wave speed) and number of steps, one thread each.
Both codes report the particles' mean vertical displacement (the answer compared: Kratos
puts its 4 points per cell at the Gauss points, petscmpm on the quarter lattice, so the two
discretisations are alike, not identical) and the wall time of the time loop; the table
gives particle-steps per second and their ratio.

``--problem column``: a laterally confined elastic column under self-weight (height 1 m,
width 1/8 m, E = 1e7 Pa, nu = 0.3, rho = 1000 kg/m^3, g = 9.81 m/s^2; rollers on the sides,
the base fixed), solved statically in one load step by each code's implicit solver (Kratos:
the MPM static solver, "analysis_type": "linear", its default AMGCL-preconditioned CG to
1e-7; petscmpm: the implicit quasi-static stepper, one linear solve (-snes_type ksponly),
CG + GAMG to 1e-7); linear MPM, 2 x 2 points a cell, ``--cells`` the
cells over the height.  Both errors are the one of cases/column.py, from each code's own
particle stresses: e = sum_p |sigma_yy,p - sigma_yy(Y_p)| V_p / (V rho g H) with the exact
sigma_yy(Y) = -rho g (H - Y); the time is each code's solution loop.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import peer_block  # tools/, beside this script
from peer_block import NU, RHO, ROOT, E, G, time_step


def _quads(n, name, element):
    """mdpa text of an n x n quad mesh of the unit square with the grid's face node sets."""
    return _rect(n, n, 1.0 / n, name, element,
                 {"xfaces": lambda i, j: i in (0, n), "yfaces": lambda i, j: j in (0, n)})


def _roller(part, constrained):
    return {"python_module": "assign_vector_variable_process",
            "kratos_module": "KratosMultiphysics",
            "Parameters": {"model_part_name": f"Background_Grid.{part}",
                           "variable_name": "DISPLACEMENT", "constrained": constrained,
                           "value": [0.0, 0.0, 0.0], "interval": [0.0, "End"]}}


DRIVER_HEAD = r'''
import json, sys, time
import KratosMultiphysics as KM
import KratosMultiphysics.MPMApplication as MPM
from KratosMultiphysics.MPMApplication.mpm_analysis import MpmAnalysis

class Timed(MpmAnalysis):
    def RunSolutionLoop(self):
        self.t_loop = time.perf_counter()
        super().RunSolutionLoop()
        self.t_loop = time.perf_counter() - self.t_loop

with open("ProjectParameters.json") as fh:
    params = KM.Parameters(fh.read())
model = KM.Model()
sim = Timed(model, params)
sim.Run()
'''

KRATOS_DRIVER = DRIVER_HEAD + r'''
mp = model.GetModelPart("MPM_Material")
n = 0
uy = 0.0
for el in mp.Elements:
    u = el.CalculateOnIntegrationPoints(MPM.MP_DISPLACEMENT, mp.ProcessInfo)[0]
    uy += u[1]
    n += 1
print("KRATOS_RESULT " + json.dumps({"particles": n, "loop_s": sim.t_loop,
                                     "mean_uy": uy / max(n, 1)}))
'''


def run_kratos(python, n, steps, work):
    dt = time_step(1.0 / n)
    for name, part, element in (("block_Body", "Parts_block", "MPMUpdatedLagrangian2D4N"),
                                ("block_Grid", "Parts_grid", "Element2D4N")):
        with open(os.path.join(work, name + ".mdpa"), "w") as fh:
            fh.write(_quads(n, part, element))
    solver = {"solver_type": "Dynamic", "time_integration_method": "explicit",
              "scheme_type": "forward_euler", "stress_update": "usl", "compressible": False,
              "time_stepping": {"time_step": dt}}
    return _run_case(python, work, n, "block", E, solver, steps * dt * 0.999999,
                     {"xfaces": [True, False, True], "yfaces": [False, True, True]},
                     KRATOS_DRIVER)


def _run_case(python, work, n, name, young, solver, end_time, rollers, driver):
    """Write the Kratos case ``name`` (its meshes name_Body / name_Grid already in
    ``work``): linear elastic plane strain, 4 points an element, gravity, ``rollers``
    (face node set -> constrained components), then run ``driver``."""
    materials = {"properties": [{
        "model_part_name": f"Initial_MPM_Material.Parts_{name}", "properties_id": 1,
        "Material": {"constitutive_law": {"name": "LinearElasticIsotropicPlaneStrain2DLaw"},
                     "Variables": {"THICKNESS": 1.0, "PARTICLES_PER_ELEMENT": 4,
                                   "DENSITY": RHO, "YOUNG_MODULUS": young,
                                   "POISSON_RATIO": NU},
                     "Tables": {}}}]}
    with open(os.path.join(work, "materials.json"), "w") as fh:
        json.dump(materials, fh)
    params = {
        "problem_data": {"problem_name": name, "parallel_type": "OpenMP",
                         "echo_level": 0, "start_time": 0.0, "end_time": end_time},
        "solver_settings": {
            **solver, "model_part_name": "MPM_Material", "domain_size": 2,
            "echo_level": 0, "analysis_type": "linear",
            "model_import_settings": {"input_type": "mdpa", "input_filename": f"{name}_Body"},
            "material_import_settings": {"materials_filename": "materials.json"},
            "problem_domain_sub_model_part_list": [f"Parts_{name}", "Parts_grid"],
            "processes_sub_model_part_list": list(rollers),
            "grid_model_import_settings": {"input_type": "mdpa",
                                           "input_filename": f"{name}_Grid"},
            "pressure_dofs": False},
        "processes": {
            "constraints_process_list": [_roller(f, c) for f, c in rollers.items()],
            "loads_process_list": [],
            "list_other_processes": [],
            "gravity": [{"python_module": "assign_gravity_to_material_point_process",
                         "kratos_module": "KratosMultiphysics.MPMApplication",
                         "Parameters": {"model_part_name": "MPM_Material",
                                        "variable_name": "MP_VOLUME_ACCELERATION",
                                        "modulus": G, "direction": [0.0, -1.0, 0.0]}}]},
        "output_processes": {}}
    with open(os.path.join(work, "ProjectParameters.json"), "w") as fh:
        json.dump(params, fh, indent=1)
    with open(os.path.join(work, "driver.py"), "w") as fh:
        fh.write(driver)
    return _run_driver(python, work, n)


def _run_driver(python, work, n):
    """Run driver.py in ``work`` with Kratos' Python, one thread; its result line."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.run([python, "driver.py"], cwd=work, capture_output=True, text=True,
                       env=env)
    for line in p.stdout.splitlines():
        if line.startswith("KRATOS_RESULT "):
            return json.loads(line.split(" ", 1)[1])
    raise SystemExit(f"Kratos run failed (n = {n}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")


def run_petscmpm(n, steps, work):
    """petscmpm on the 2D block (tools/peer_block.py), in this table's terms: the loop time
    over every step (Kratos' is the whole solution loop too)."""
    r = peer_block.run_petscmpm(n, steps, work, 2)
    return {"particles": r["particles"], "loop_s": r["per_step"] * r["steps"],
            "mean_uy": r["mean_u"]}


COLUMN_W, COLUMN_E = 0.125, 1e7

KRATOS_COLUMN_DRIVER = DRIVER_HEAD + r'''
mp = model.GetModelPart("MPM_Material")
info = mp.ProcessInfo
RHO, G, H = %(rho)r, %(g)r, 1.0
err = vol = 0.0
n = 0
for el in mp.Elements:
    s = el.CalculateOnIntegrationPoints(MPM.MP_CAUCHY_STRESS_VECTOR, info)[0]
    x = el.CalculateOnIntegrationPoints(MPM.MP_COORD, info)[0]
    u = el.CalculateOnIntegrationPoints(MPM.MP_DISPLACEMENT, info)[0]
    v = el.CalculateOnIntegrationPoints(MPM.MP_VOLUME, info)[0]
    Y = x[1] - u[1]
    err += abs(s[1] + RHO * G * (H - Y)) * v
    vol += v
    n += 1
print("KRATOS_RESULT " + json.dumps({"particles": n, "loop_s": sim.t_loop,
                                     "stress_error": err / (vol * RHO * G * H)}))
'''


def run_kratos_column(python, n, work):
    """The static column in Kratos: n cells over the height, n/8 over the width."""
    h = 1.0 / n
    nx = round(COLUMN_W / h)
    for name, part, element in (("column_Body", "Parts_column", "MPMUpdatedLagrangian2D4N"),
                                ("column_Grid", "Parts_grid", "Element2D4N")):
        with open(os.path.join(work, name + ".mdpa"), "w") as fh:
            fh.write(_rect(nx, n, h, part, element,
                           {"xfaces": lambda i, j: i in (0, nx), "base": lambda i, j: j == 0}))
    solver = {"solver_type": "Static", "compressible": True, "time_stepping": {"time_step": 1.0}}
    return _run_case(python, work, n, "column", COLUMN_E, solver, 1.0,
                     {"xfaces": [True, False, True], "base": [False, True, True]},
                     KRATOS_COLUMN_DRIVER % {"rho": RHO, "g": G})


def _rect(nx, ny, h, name, element, faces):
    """mdpa text of an nx x ny quad mesh of [0, nx h] x [0, ny h]: nodes, elements and, for
    the grid (Element2D4N), the node sets ``faces`` (name -> predicate on the node's (i, j))
    that the constraints name."""
    lines = ["Begin ModelPartData", "End ModelPartData", "Begin Properties 0",
             "End Properties", "Begin Nodes"]
    nid = {}
    for j in range(ny + 1):
        for i in range(nx + 1):
            nid[i, j] = len(nid) + 1
            lines.append(f"{nid[i, j]} {i * h:.15g} {j * h:.15g} 0.0")
    lines += ["End Nodes", f"Begin Elements {element}"]
    e = 0
    for j in range(ny):
        for i in range(nx):
            e += 1
            lines.append(f"{e} 0 {nid[i, j]} {nid[i + 1, j]} {nid[i + 1, j + 1]} "
                         f"{nid[i, j + 1]}")
    lines.append("End Elements")
    sets = {name: (list(nid.values()), list(range(1, e + 1)))}
    if element == "Element2D4N":
        for face, on in faces.items():
            sets[face] = ([k for (i, j), k in nid.items() if on(i, j)], [])
    for part, (nodes, elems) in sets.items():
        lines += [f"Begin SubModelPart {part}", "Begin SubModelPartNodes",
                  *map(str, nodes), "End SubModelPartNodes", "Begin SubModelPartElements",
                  *map(str, elems), "End SubModelPartElements",
                  "Begin SubModelPartConditions", "End SubModelPartConditions",
                  "End SubModelPart"]
    return "\n".join(lines) + "\n"


def run_petscmpm_column(n, work):
    summ = os.path.join(work, "s.json")
    cmd = [os.path.join(ROOT, ".venv", "bin", "python"), "-m", "petscmpm", "-mpm_case",
           "column", "-mpm_dim", "2", "-column_height", "1", "-column_width", repr(COLUMN_W),
           "-column_E", repr(COLUMN_E), "-column_nu", repr(NU), "-column_rho", repr(RHO),
           "-column_g", repr(G), "-mpm_material", "linear_elastic", "-mpm_shape", "linear",
           "-mpm_ppc", "2", "-mpm_h", repr(1.0 / n), "-mpm_stepper", "implicit",
           "-mpm_implicit_mode", "quasistatic", "-mpm_load_steps", "1",
           "-mpm_final_time", "1", "-ksp_type", "cg", "-pc_type", "gamg",
           # one linear solve to Kratos' Krylov tolerance (its "analysis_type": "linear")
           "-snes_type", "ksponly", "-ksp_rtol", "1e-7", "-mpm_summary", summ]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(p.stdout + p.stderr)
    with open(summ) as fh:
        s = json.load(fh)
    return {"particles": s["particles"], "loop_s": s["loop_time_s"],
            "stress_error": s["errors"]["stress_normalised"]}


def column_table(python, cells):
    print("| cells (height x width) | particles | Kratos [s] | petscmpm [s] | petscmpm / "
          "Kratos speed | stress error Kratos | stress error petscmpm |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work:  # warm-up: numba's cache, the file system
        run_kratos_column(python, cells[0], work)
        run_petscmpm_column(cells[0], work)
    for n in cells:
        with tempfile.TemporaryDirectory() as work:
            k = run_kratos_column(python, n, work)
            p = run_petscmpm_column(n, work)
        print(f"| {n} x {round(COLUMN_W * n)} | {p['particles']} (Kratos {k['particles']}) | "
              f"{k['loop_s']:.3f} | {p['loop_s']:.3f} | {k['loop_s'] / p['loop_s']:.1f} | "
              f"{k['stress_error']:.3e} | {p['stress_error']:.3e} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kratos-python", default="/tmp/kratos/bin/python")
    ap.add_argument("--cells", default="50,100")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--problem", choices=("block", "column"), default="block")
    a = ap.parse_args(argv)
    if a.problem == "column":
        return column_table(a.kratos_python, [int(c) for c in a.cells.split(",")])
    print("| cells | particles | steps | Kratos [s] | petscmpm [s] | Kratos particle-steps/s | "
          "petscmpm particle-steps/s | speed-up | mean u_y Kratos | mean u_y petscmpm | "
          "relative difference |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in (int(c) for c in a.cells.split(",")):
        with tempfile.TemporaryDirectory() as work:
            t0 = time.perf_counter()
            k = run_kratos(a.kratos_python, n, a.steps, work)
            k.setdefault("wall", time.perf_counter() - t0)
            p = run_petscmpm(n, a.steps, work)
        rk = k["particles"] * a.steps / k["loop_s"]
        rp = p["particles"] * a.steps / p["loop_s"]
        diff = abs(k["mean_uy"] - p["mean_uy"]) / max(abs(p["mean_uy"]), 1e-300)
        print(f"| {n} x {n} | {p['particles']} | {a.steps} | {k['loop_s']:.3f} | "
              f"{p['loop_s']:.3f} | {rk:.3g} | {rp:.3g} | {rp / rk:.1f} | "
              f"{k['mean_uy']:.6e} | {p['mean_uy']:.6e} | {diff:.1e} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())
