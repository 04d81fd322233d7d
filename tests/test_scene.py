"""Scenes of several bodies from options (-mpm_case scene): seeding, materials per body,
K0 initial stress, region BCs, excavation.  Run under mpiexec -n 2."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pytest
from mpmtest import COMM, all_true, make_sim, read_opts_file, run_case


def _gather(sim, names):
    """Fields of all particles sorted by id, broadcast to every rank."""
    return COMM.bcast(sim.gather_fields(names), root=0)


def _shared_dir():
    d = tempfile.mkdtemp(prefix="petscmpm-scene-") if COMM.rank == 0 else None
    return COMM.bcast(d, root=0)


def _column_error(f, rho, g, l0):
    """The column case's stress error (cases/column.py) from gathered fields."""
    F, s, X, v0 = f["F"], f["stress"], f["X0"], f["vol0"][:, 0]
    vol = v0 * (F[:, 0] * F[:, 3] - F[:, 1] * F[:, 2])
    exact = -rho * g * (l0 - X[:, 1])
    return float(np.sum(np.abs(s[:, 3] - exact) * vol) / (v0.sum() * rho * g * l0))


def test_scene_column_reproduces_the_column_case():
    # Claim: the self-weight column written as a scene (options/scene_column.opts) seeds the
    # column case's particles (same ids and positions) and gives the same energies and the
    # same stress error to 1e-12 (both runs do the same arithmetic: round-off only).
    col = run_case(read_opts_file("column_self_weight.opts"))
    scn = run_case(read_opts_file("scene_column.opts"))
    names = ["x", "F", "stress", "X0", "vol0", "mass"]
    a, b = _gather(col, names), _gather(scn, names)
    same_ids = np.array_equal(a["id"], b["id"]) and np.array_equal(a["X0"], b["X0"])
    ea, eb = col.summary["energy"], scn.summary["energy"]
    close = all(abs(ea[k] - eb[k]) <= 1e-12 * max(abs(ea[k]), 1e-30)
                for k in ("kinetic", "strain"))
    err_a = col.summary["errors"]["stress_normalised"]
    err_b = _column_error(b, 1000.0, 10.0, 1.0)
    assert all_true(same_ids and close and abs(err_a - err_b) <= 1e-12 * err_a), \
        (ea, eb, err_a, err_b)
    body = scn.summary["bodies"]["soil"]
    assert all_true(body["particles"] == a["id"].shape[0]
                    and abs(body["mass"] - 1000.0 * 0.125) < 1e-9)


POLY = [(0, 0), (3, 0), (3, 1), (2, 1), (1, 2), (0, 2)]


def _write_polygon_mesh(path):
    """The polygon POLY as two quads and two triangles, gmsh format (meshio)."""
    import meshio

    pts = np.array([(0, 0), (1.5, 0), (3, 0), (3, 1), (1.5, 1), (0, 1), (2, 1), (1, 2),
                    (0, 2)], dtype=float)
    # a non-conforming union (node 4 hangs on the triangles' edge): a region, not an FE mesh
    cells = [("quad", np.array([[0, 1, 4, 5], [1, 2, 3, 4]])),
             ("triangle", np.array([[5, 6, 7], [5, 7, 8]]))]
    meshio.write(path, meshio.Mesh(np.c_[pts, np.zeros(len(pts))], cells),
                 file_format="gmsh22", binary=False)


def _polygon_mesh_file():
    """POLY's mesh written once by rank 0 into a directory all ranks see."""
    path = os.path.join(_shared_dir(), "poly.msh")
    if COMM.rank == 0:
        _write_polygon_mesh(path)
    COMM.Barrier()
    return path


def _scene(geometry, extra=None):
    opts = {"mpm_case": "scene", "mpm_dim": 2, "scene_domain": "0,0,4,3",
            "scene_bodies": "soil", "body_soil_geometry": geometry, "mpm_h": 0.25,
            "mpm_ppc": 2, "mpm_shape": "cpdi1", "mpm_final_time": 1e-3}
    opts.update(extra or {})
    return opts


def test_polygon_and_its_mesh_seed_the_same_particles():
    # Claim: a polygon and a meshio (gmsh) mesh of it seed exactly the same lattice points
    # (count, mass and positions bit for bit), including the points that lie on the slope
    # edge x + y = 3 and on the mesh's inner edges (each counted once).
    path = _polygon_mesh_file()
    poly = "polygon:" + ",".join(f"{c:g}" for p in POLY for c in p)
    a = make_sim(_scene(poly))
    b = make_sim(_scene("mesh:" + path))
    fa, fb = _gather(a, ["x", "mass"]), _gather(b, ["x", "mass"])
    on_edge = int(np.sum(np.abs(fa["x"].sum(axis=1) - 3.0) < 1e-12))
    ok = (np.array_equal(fa["id"], fb["id"]) and np.array_equal(fa["x"], fb["x"])
          and np.array_equal(fa["mass"], fb["mass"]) and on_edge > 0)
    # the lattice of 1/8 m spacing covers the polygon's 4.5 m^2 to within the edge points
    area = fa["mass"].sum() / 1000.0
    assert all_true(ok and abs(area - 4.5) < 0.1), (fa["x"].shape, fb["x"].shape, area)


def test_later_body_overwrites_earlier_and_overlay_adds():
    # Claim: a disk inclusion (second body) takes the lattice points of the block inside
    # it, so the particle count is that of the block alone; an overlay body adds its own.
    base = _scene("box:0,0,2,2", {"scene_bodies": "soil,rock",
                                  "body_rock_geometry": "disk:1,1,0.5",
                                  "body_rock_density": 2500})
    s = make_sim(base)
    f = _gather(s, ["x", "body", "mass"])
    n_block = 16 * 16  # (2 m / 0.125 m)^2 lattice points
    in_disk = np.hypot(f["x"][:, 0] - 1, f["x"][:, 1] - 1) <= 0.5
    ok = (f["x"].shape[0] == n_block and np.all(f["body"][in_disk, 0] == 1)
          and np.all(f["body"][~in_disk, 0] == 0)
          and np.allclose(f["mass"][in_disk, 0], 2500 * 0.125**2, rtol=1e-14))
    over = make_sim({**base, "body_rock_overlay": "true"})
    g = _gather(over, ["x"])
    assert all_true(ok and g["x"].shape[0] == n_block + int(in_disk.sum())), \
        (f["x"].shape, g["x"].shape)


def _layers(h=0.0625, extra=None):
    opts = read_opts_file("scene_layers.opts")
    opts.update({"mpm_h": h, "mpm_monitor": 0})
    opts.update(extra or {})
    return opts


def _overburden(f, g):
    """-sum rho_i g dz_i of the particles above each one in its lattice column (+ half of
    its own), computed here independently of petscmpm.initial_stress."""
    x = f["x"]
    rho = f["mass"][:, 0] / f["vol0"][:, 0]
    dz = np.sqrt(f["vol0"][:, 0])
    out = np.empty(x.shape[0])
    for p in range(x.shape[0]):
        col = np.abs(x[:, 0] - x[p, 0]) < 1e-9
        above = col & (x[:, 1] > x[p, 1])
        out[p] = -g * (np.sum(rho[above] * dz[above]) + 0.5 * rho[p] * dz[p])
    return out


def test_k0_stress_is_the_weight_of_the_layers_above():
    # Claim: with -scene_initial_stress k0, sigma_yy at every particle equals
    # -sum rho_i g dz_i over the material above it to 1e-12 relative (round-off of a sum of
    # ~30 terms) and sigma_xx = K0 sigma_yy with K0 = nu/(1 - nu) of each layer.
    sim = make_sim(_layers())
    f = _gather(sim, ["x", "stress", "mass", "vol0", "body"])
    sv = _overburden(f, 9.81)
    s = f["stress"]
    k0 = np.where(f["body"][:, 0] == 0, 0.4 / 0.6, 0.25 / 0.75)
    ok_v = np.max(np.abs(s[:, 3] - sv) / np.abs(sv)) < 1e-12
    ok_h = np.max(np.abs(s[:, 0] - k0 * sv) / np.abs(sv)) < 1e-12
    assert all_true(ok_v and ok_h and np.all(s[:, 1] == 0.0)), \
        (np.max(np.abs(s[:, 3] - sv) / np.abs(sv)))


def _layered_exact(y):
    """sigma_yy of the layered column of scene_layers.opts (clay 0-1 m, sand 1-1.5 m)."""
    g = 9.81
    return np.where(y >= 1.0, -1600 * g * (1.5 - y), -1600 * g * 0.5 - 1800 * g * (1.0 - y))


def _gravity_stage_error(h):
    opts = _layers(h, {"scene_initial_stress": "none", "mpm_stepper": "implicit",
                       "mpm_implicit_mode": "quasistatic", "mpm_load_steps": 1,
                       "mpm_final_time": 1, "snes_rtol": 1e-10, "snes_atol": 1e-8,
                       "ksp_type": "cg", "pc_type": "gamg"})
    opts.pop("mpm_monitor")
    sim = run_case(opts)
    f = _gather(sim, ["X0", "stress", "vol0"])
    exact = _layered_exact(f["X0"][:, 1])
    v = f["vol0"][:, 0]
    return float(np.sum(np.abs(f["stress"][:, 3] - exact) * v) / (v.sum() * 1600 * 9.81
                                                                   * 1.5)), sim


def test_implicit_gravity_stage_converges_to_the_layered_column():
    # Claim: gravity loading of the two layers (implicit quasi-static, linear elastic, no
    # K0) converges to the layered column's exact sigma_yy at first order: measured
    # 2.26e-2, 1.13e-2, 5.64e-3 (and 2.82e-3 at h = 1/64), halving exactly with h, because
    # CPDI1 on a grid-aligned column gives a displacement linear in each cell, so the
    # stress is constant over a cell's particles while the exact one varies by rho g h.
    from mpmtest import fitted_rate

    hs = (0.125, 0.0625, 0.03125)
    errs = [_gravity_stage_error(h)[0] for h in hs]
    ok = errs[2] < errs[1] < errs[0] and errs[1] < 0.02 and fitted_rate(hs, errs) > 0.95
    assert all_true(ok), errs


def _confined_pair(h):
    """Two stacked layers (nu 0.2 below, 0.4 above), rollers at the sides, fixed base, the
    top pushed down by 1 % through a region BC; no gravity (quasi-static, implicit)."""
    return {"mpm_case": "scene", "mpm_dim": 2, "scene_domain": "0,0,0.25,1",
            "scene_bodies": "lower,upper",
            "body_lower_geometry": "box:0,0,0.25,0.5", "body_lower_nu": 0.2,
            "body_lower_E": 1e6,
            "body_upper_geometry": "box:0,0.5,0.25,1", "body_upper_nu": 0.4,
            "body_upper_E": 1e6,
            "scene_bc_top_region": f"box:0,{1 - h / 4},0.25,1",
            "scene_bc_top_kind": "velocity:0,-0.01",
            "mpm_bc_xmin": "roller", "mpm_bc_xmax": "roller", "mpm_bc_ymin": "fixed",
            "mpm_h": h, "mpm_ppc": 2, "mpm_shape": "cpdi1", "mpm_stepper": "implicit",
            "mpm_implicit_mode": "quasistatic", "mpm_final_time": 1, "snes_rtol": 1e-12,
            "snes_atol": 1e-9, "ksp_type": "cg", "pc_type": "gamg", "ksp_rtol": 1e-12}


def test_two_materials_stress_jumps_across_the_interface():
    # Claim: under a uniform top load q the confined layers carry sigma_yy = -q in both
    # (continuous across the interface) and sigma_xx = nu_i/(1 - nu_i) sigma_yy in each:
    # 0.25 q below and 0.667 q above.  The discrete solution is exact here (each layer's
    # strain is uniform and the shapes reproduce piecewise-linear displacements, even in
    # the cells the interface crosses), so the tolerance is the solver's: 1e-8 relative
    # at every particle, on two grids (measured: 2e-11).
    for h in (0.0625, 0.03125):
        sim = run_case(_confined_pair(h))
        f = _gather(sim, ["X0", "stress", "vol0"])
        s, y, v = f["stress"], f["X0"][:, 1], f["vol0"][:, 0]
        q = -np.sum(s[:, 3] * v) / v.sum()
        k0 = np.where(y < 0.5, 0.25, 0.4 / 0.6)
        dv = float(np.max(np.abs(s[:, 3] + q)) / q)
        dk = float(np.max(np.abs(s[:, 0] / s[:, 3] - k0)))
        # the region's reaction is the resultant of sigma_yy over the top, -q * 0.25 m
        ry = sim.summary["regions"]["top"]["reaction"][1]
        dr = abs(ry + 0.25 * q) / (0.25 * q)
        assert all_true(q > 1e4 and dv < 1e-8 and dk < 1e-8 and dr < 1e-8), (h, q, dv, dk, dr)


def test_excavation_removes_exactly_the_particles_inside():
    # Claim: -scene_excavation removes the particles inside its region at the start and
    # nothing else: the remaining ids are all ids minus those inside, and every field of
    # the remaining particles is unchanged (K0 stress included).
    opts = _layers()
    full = make_sim(opts)
    cut = make_sim({**opts, "scene_excavation": "polygon:0.25,1,0.5,1,0.5,1.5,0.25,1.5"})
    names = ["x", "stress", "mass", "v"]
    a, b = _gather(full, names), _gather(cut, names)
    x = a["x"]
    inside = (x[:, 0] >= 0.25) & (x[:, 1] >= 1.0) & (x[:, 1] <= 1.5)
    keep = np.flatnonzero(~inside)
    ok = np.array_equal(a["id"][keep], b["id"]) and all(
        np.array_equal(a[n][keep], b[n]) for n in names)
    exc = cut.run()["excavation"]
    ok = ok and exc["particles"] == int(inside.sum()) and \
        abs(exc["mass"] - a["mass"][inside].sum()) < 1e-9 * exc["mass"]
    assert all_true(ok), (a["id"].shape, b["id"].shape, exc, int(inside.sum()))


def test_profile_makes_a_parameter_linear_in_elevation():
    # Claim: -body_NAME_profile_PARAM z1,v1,z2,v2 gives each particle the parameter
    # interpolated at its elevation and constant beyond the ends (checked on every particle
    # exactly), for the strength and the sensitivity of a Tresca clay and for E (the Lame
    # constants of each particle); a profile outside the parameter's range is refused.
    opts = _scene("box:0,0,4,3", {"body_soil_material": "tresca",
                                  "body_soil_profile_tresca_su": "1,2e4,2,1e4",
                                  "body_soil_profile_tresca_sensitivity": "0,25,3,5",
                                  "body_soil_tresca_xi95": 1.2,
                                  "body_soil_profile_E": "0,1e6,3,4e6"})
    sim = make_sim(opts)
    f = _gather(sim, ["x", "tresca_params", "lame"])
    z = f["x"][:, 1]
    prm = f["tresca_params"]
    mu = np.interp(z, [0, 3], [1e6, 4e6]) / 2.0  # nu = 0 (the default)
    ok = (np.array_equal(prm[:, 0], np.interp(z, [1, 2], [2e4, 1e4]))
          and np.array_equal(prm[:, 3], 1.0 / np.interp(z, [0, 3], [25, 5]))
          and np.all(prm[:, 4] == 1.2) and np.allclose(f["lame"][:, 1], mu, rtol=1e-15))
    from petscmpm.errors import UserError

    msg = ""
    try:
        make_sim({**opts, "body_soil_profile_tresca_sensitivity": "0,25,3,0.5"})
    except UserError as exc:
        msg = str(exc)
    assert all_true(ok and "tresca_sensitivity allowed: a real number >= 1.0" in msg), msg


@pytest.mark.parametrize("extra,expect", [
    ({"body_rock_E": 1e6}, "option -body_rock_E: unknown body 'rock'"),
    ({"body_soil_geometry": "polygon:0,0,1,1,1,0,0,1"}, "the polygon crosses itself"),
    ({"body_soil_geometry": "mesh:/nonexistent/x.msh"}, "does not exist"),
    ({"body_soil_geometry": "disk:10,10,0.01"}, "outside the grid box"),
    ({"body_soil_geometry": "disk:1,1,0.01"}, "receives no particle"),
    ({"body_soil_profile_E": "2,1e6,1,2e6"}, "must increase"),
    ({"body_soil_tresca_su": 1e3}, "option -body_soil_tresca_su 1000.0: not used"),
    ({"scene_excavation": "box:10,10,11,11"}, "outside the grid box"),
    ({"scene_bodies": "so_il"}, "must match [a-z][a-z0-9]*"),
    ({"body_soil_foo": 1}, "option -body_soil_foo 1: unknown option"),
])
def test_bad_scene_input_is_one_line(extra, expect):
    # Claim: each bad scene gives one UserError line naming the option.
    from petscmpm.errors import UserError

    msg = ""
    try:
        make_sim(_scene("box:0,0,2,2", extra))
    except UserError as exc:
        msg = str(exc)
    assert all_true(expect in msg and "\n" not in msg), msg


def test_mesh_with_only_lines_or_garbage_is_refused():
    # Claim: a mesh file holding only lines, or bytes meshio cannot parse, is one line
    # naming the file and what is wrong.
    import meshio

    from petscmpm.errors import UserError

    d = _shared_dir()
    lines, junk = os.path.join(d, "lines.vtu"), os.path.join(d, "junk.msh")
    if COMM.rank == 0:
        meshio.write(lines, meshio.Mesh(np.array([[0, 0, 0], [1, 0, 0.0]]),
                                        [("line", np.array([[0, 1]]))]))
        with open(junk, "w") as fh:
            fh.write("$MeshFormat\nthis is not gmsh\n")
    COMM.Barrier()
    msgs = []
    for path in (lines, junk):
        try:
            make_sim(_scene("mesh:" + path))
            msgs.append("")
        except UserError as exc:
            msgs.append(str(exc))
    ok = ("has no 2D cells" in msgs[0] and "line" in msgs[0] and "meshio cannot read" in
          msgs[1] and "junk.msh" in msgs[1] and all("\n" not in m for m in msgs))
    assert all_true(ok), msgs


def test_scene_is_rank_independent_with_two_bodies():
    # Claim: a two-body explicit scene (a dense disk dropped on a block) gives the same
    # energies per body on 1 rank as on 2, to round-off (1e-12 of the total energy).
    from mpmtest import PYTHON, run_child

    opts = _scene("box:0,0,4,1", {"scene_bodies": "soil,ball",
                                  "body_ball_geometry": "disk:2,1.6,0.4",
                                  "body_ball_material": "neo_hookean",
                                  "body_ball_density": 3000, "body_soil_E": 1e6,
                                  "mpm_gravity": "0,-9.81", "mpm_bc_ymin": "fixed",
                                  "mpm_final_time": 0.05})
    two = run_case(opts).summary
    d = _shared_dir()
    js = os.path.join(d, "one.json")
    args = [PYTHON, "-m", "petscmpm"] + [w for k, v in opts.items() for w in (f"-{k}", str(v))]
    rc, out, err = run_child(args + ["-mpm_summary", js])
    import json

    one = json.load(open(js)) if COMM.rank == 0 and rc == 0 else None
    one = COMM.bcast(one, root=0)
    # relative to the scene's total energy: the ball's strain energy (0.2 J of ~400 J) is
    # a difference of O(1) terms of the neo-Hookean W, whose own relative round-off is
    # eps_machine / strain^2 ~ 1e-10
    scale = sum(two["bodies"][b][k] for b in ("soil", "ball") for k in ("kinetic", "strain"))
    ok = rc == 0 and all(
        abs(one["bodies"][b][k] - two["bodies"][b][k]) <= 1e-12 * scale
        for b in ("soil", "ball") for k in ("kinetic", "strain")) and all(
        one["bodies"][b]["mass"] == two["bodies"][b]["mass"] for b in ("soil", "ball"))
    assert all_true(ok and two["bodies"]["ball"]["kinetic"] > 0), (rc, err[-1500:], one, two)


def test_scene_vertical_cut_reproduces_the_vertical_cut_case():
    # Claim: options/scene_vertical_cut.opts (a box body, gravity ramped by
    # -scene_gravity_ramp) does the vertical_cut case's arithmetic: the same particles and
    # the same energies after 40 steps of the collapse, to 1e-12 relative.
    a = run_case({**read_opts_file("vertical_cut.opts"), "mpm_max_steps": 40,
                  "mpm_monitor": 0})
    b = run_case({**read_opts_file("scene_vertical_cut.opts"), "mpm_max_steps": 40,
                  "mpm_monitor": 0})
    ea, eb = a.summary["energy"], b.summary["energy"]
    ok = a.summary["particles"] == b.summary["particles"] and all(
        abs(ea[k] - eb[k]) <= 1e-12 * abs(ea[k]) for k in ("kinetic", "strain"))
    assert all_true(ok and ea["kinetic"] > 0), (ea, eb)


def test_element_seeding_shares_out_each_cells_area():
    # Claim: -body_NAME_seed elements puts k^2 particles in each mesh cell (2 quads and 2
    # triangles, k = 3: 36 particles) whose volumes add up to the mesh's area (4.5 m^2)
    # to round-off; the particles lie inside the mesh.
    path = _polygon_mesh_file()
    sim = make_sim(_scene("mesh:" + path, {"body_soil_seed": "elements",
                                            "body_soil_ppc": 3}))
    f = _gather(sim, ["x", "vol0"])
    from petscmpm.geometry import Polygon

    inside = Polygon(np.array(POLY, float)).contains(f["x"])
    ok = (f["x"].shape[0] == 36 and abs(f["vol0"].sum() - 4.5) < 1e-13 and inside.all()
          and np.unique(f["id"]).size == 36)
    assert all_true(ok), (f["x"].shape, f["vol0"].sum())


def test_bad_scene_on_two_ranks_is_one_line_without_traceback():
    # Claim: from the command line on 2 ranks, a bad scene stops with exit code 1 and one
    # 'petscmpm: error:' line, no traceback and no hang (the checks are collective).
    from mpmtest import PYTHON, run_child

    base = ["mpiexec", "-n", "2", PYTHON, "-m", "petscmpm", "-options_file",
            "options/scene_layers.opts", "-mpm_final_time", "1e-4"]
    for extra, expect in ((["-body_rock_E", "1"], "unknown body 'rock'"),
                          (["-body_sand_geometry", "polygon:0,1,0.5,1.5,0.5,1,0,1.5"],
                           "crosses itself"),
                          (["-scene_excavation", "disk:9,9,1"], "outside the grid box"),
                          (["-mpm_restart", "/nonexistent.h5"], "no such file")):
        rc, out, err = run_child(base + extra, timeout=120)
        lines = [ln for ln in (out + err).splitlines() if "error" in ln.lower()]
        ok = rc == 1 and len(lines) == 1 and expect in lines[0] and "Traceback" not in out + err
        assert all_true(ok), (extra, rc, out[-1500:], err[-1500:])


def test_moving_region_carries_a_block_rigidly():
    # Claim: a region BC that moves with its prescribed velocity keeps constraining the
    # nodes under the block it carries: every particle ends displaced by v T (FLIP on a
    # uniform grid velocity: exact to round-off, 1e-12 of the displacement), and the summary
    # reports the region's displacement v T.
    opts = _scene("box:0.5,0.5,1.5,1.5", {"scene_domain": "0,0,4,2",
                                          # one cell beyond the block: every node
                                          # with mass is constrained
                                          "scene_bc_carrier_region": "box:0.25,0.25,1.75,1.75",
                                          "scene_bc_carrier_kind": "velocity:0.5,0",
                                          "scene_bc_carrier_moving": "true",
                                          "mpm_dt": 1e-3, "mpm_final_time": 1.0})
    sim = run_case(opts)
    f = _gather(sim, ["x", "X0"])
    u = f["x"] - f["X0"]
    ok = np.max(np.abs(u[:, 0] - 0.5)) < 1e-12 * 0.5 and np.max(np.abs(u[:, 1])) < 1e-12
    disp = sim.summary["regions"]["carrier"]["displacement"]
    assert all_true(ok and abs(disp[0] - 0.5) < 1e-12), (np.abs(u[:, 0] - 0.5).max(), disp)
