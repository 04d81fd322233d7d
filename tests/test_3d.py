"""Three dimensions (issue 21): the 3D vibration MMS, rank independence, the 3D shapes'
partition of unity next to rank boundaries, 3D output and the one-line refusals."""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np
import pytest
from mpi4py.MPI import MAX
from mpmtest import (
    COMM,
    PYTHON,
    all_true,
    fitted_rate,
    make_sim,
    read_opts_file,
    run_case,
    run_child,
)
from petsc4py import PETSc

from petscmpm.steppers.frames import evaluate_shapes

BASE = read_opts_file("mms_vibration_3d.opts")
BASE.pop("mpm_monitor", None)
SHAPES_3D = ("linear", "ugimp", "bspline2", "bspline3", "cpdi1")


def test_vibration_3d_small_amplitude_displacement_rate_at_least_1_8():
    # Claim (issue 21; seed eq. 148-151 per component): with A = 1e-4 no particle crosses a
    # cell and linear MPM converges at (at least) second order in displacement, as in 1D/2D.
    # Measured: 2.96e-5, 5.19e-6, 4.96e-7 at h = 1/4, 1/8, 1/16 (fitted rate 2.95: the end
    # time is a full period, where u_x and u_y cross zero); 1.8 as the 1D test allows.
    hs = [1 / 4, 1 / 8, 1 / 16]
    errs = [run_case({**BASE, "mpm_h": h}).summary["errors"]["displacement_rms"] for h in hs]
    rate = fitted_rate(hs, errs)
    PETSc.Sys.Print(f"\n3D linear: errors {errs}, fitted displacement rate {rate:.3f}")
    assert all_true(rate >= 1.8), (rate, errs)


@pytest.mark.parametrize("shape", SHAPES_3D)
def test_3d_one_and_two_ranks_give_the_same_particle_fields(shape):
    # Claim: the 3D decomposition (1 x 1 x 2 ranks: z split) changes only the order of
    # floating-point sums: particle fields agree to 1e-12 relative (measured 3-4e-15).
    # A = 0.1 makes particles cross the rank boundary (asserted: migrations > 0).
    opts = {**BASE, "mms_amplitude": 0.1, "mpm_h": 1 / 8, "mpm_shape": shape,
            "mpm_final_time": 0.01}
    names = ["x", "v", "stress", "F"]
    two = run_case(opts)
    f2 = two.gather_fields(names)
    migrated = COMM.allreduce(two.migrated)
    worst = 0.0
    if COMM.rank == 0:
        f1 = run_case(opts, comm=PETSc.COMM_SELF).gather_fields(names)
        for k in ("id", *names):
            a, b = f1[k].astype(float), f2[k].astype(float)
            worst = max(worst, np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))
    worst = COMM.bcast(worst)
    PETSc.Sys.Print(f"\n3D {shape}: max relative difference {worst:.2e}, {migrated} migrations")
    assert all_true(worst <= 1e-12 and migrated > 0), (worst, migrated)


def _node_positions(grid, idx):
    """Coordinates (n, nn, 3) of the ghosted-local node indices ``idx``."""
    gs, gz = grid.ghost_start, grid.ghost_size
    ijk = np.stack([idx % gz[0], (idx // gz[0]) % gz[1], idx // (gz[0] * gz[1])], axis=-1)
    return grid.lo + grid.h * (ijk + gs)


@pytest.mark.parametrize("shape", SHAPES_3D)
def test_3d_shapes_reproduce_constants_and_linear_fields_next_to_rank_boundaries(shape):
    # Claim: every 3D shape has partition of unity, zero gradient sum and reproduces linear
    # fields (sum_i N_i x_i = x_p, sum_i x_i (x) grad N_i = I; the B-splines' and uGIMP's
    # face treatment keeps both), on every rank, with its ghosted-local node indices
    # inside the rank's ghosted block: round-off only (1e-12).  A = 0.1 moves the
    # particles off the lattice; the particles in the cells next to the rank boundary
    # (z = 1/2 on 2 ranks) are checked by the same sums (asserted present).
    sim = make_sim({**BASE, "mms_amplitude": 0.1, "mpm_h": 1 / 8, "mpm_shape": shape})
    evaluate_shapes(sim)
    n, grid, c = sim.particles.local_size, sim.grid, sim.cache
    w, gw, idx = c.w[:n], c.gw[:n], c.idx[:n]
    with sim.particles.access("x") as x:
        xp = np.array(x)
    xi = _node_positions(grid, idx)
    unity = np.abs(w.sum(axis=1) - 1.0).max()
    grad = np.abs(gw.sum(axis=1)).max() * grid.h
    linear = np.abs(np.einsum("pk,pkd->pd", w, xi) - xp).max() / grid.h
    ident = np.abs(np.einsum("pka,pkb->pab", xi, gw) - np.eye(3)).max()
    inside = idx.min() >= 0 and idx.max() < int(np.prod(grid.ghost_size))
    near = COMM.allreduce(int(np.sum(np.abs(xp[:, 2] - 0.5) < grid.h)))
    worst = COMM.allreduce(max(unity, grad, linear, ident), op=MAX)
    PETSc.Sys.Print(f"\n3D {shape}: worst {worst:.2e}, {near} particles next to z = 1/2")
    assert all_true(worst <= 1e-12 and inside and near > 0), (unity, grad, linear, ident)


def test_3d_output_is_read_by_meshio_as_hexahedra():
    # Claim: the grid of a 3D run is written as hexahedra (8 nodes a cell, VTK order) and
    # its particles as vectors of 3 and tensors of 9: meshio reads both series.
    import meshio

    base = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-3d-") if COMM.rank == 0 else None)
    stem = os.path.join(base, "vib")
    sim = run_case({**BASE, "mpm_h": 1 / 4, "mpm_output": stem, "mpm_output_interval": 10})
    total = sim.particles.global_size  # collective
    ok = True
    if COMM.rank == 0:
        with meshio.xdmf.TimeSeriesReader(stem + "_grid.xdmf") as r:
            pts, cells = r.read_points_cells()
            _, grid_data, _ = r.read_data(r.num_steps - 1)
        with meshio.xdmf.TimeSeriesReader(stem + ".xdmf") as r:
            r.read_points_cells()  # the reader's mesh first (meshio needs it)
            _, part_data, _ = r.read_data(r.num_steps - 1)
        hexa = cells[0]
        lower = pts[hexa.data[0]]
        ok = (hexa.type == "hexahedron" and hexa.data.shape == (64, 8) and pts.shape == (125, 3)
              and np.allclose(lower.min(0), 0.0) and np.allclose(lower.max(0), 0.25)
              and grid_data["velocity"].shape == (125, 3)
              and part_data["stress"].shape == (total, 9))
    assert all_true(COMM.bcast(ok))


@pytest.mark.parametrize("extra,expect", [
    (["-mpm_shape", "cpdi2"], "option -mpm_shape: value 'cpdi2' is not allowed with -mpm_dim 3;"
     " shapes in 3D: bspline2|bspline3|cpdi1|linear|ugimp"),
    (["-mpm_implicit_frame", "total", "-mpm_stepper", "implicit"], "option "
     "-mpm_implicit_frame: value 'total' is not allowed with -mpm_dim 3; 3D supports updated"),
    (["-mpm_antilocking", "cell"], "option -mpm_antilocking: value 'cell' is not allowed with "
     "-mpm_dim 3; 3D supports none"),
    (["-mpm_bc_zmin", "friction:0.3"], "option -mpm_bc_zmin: value 'friction:0.3' is not "
     "allowed with -mpm_dim 3"),
])
def test_3d_refuses_what_it_does_not_support_in_one_line(extra, expect):
    # Claim: a feature without a 3D kernel is refused before any particle exists, in one
    # line naming the option, the value and what 3D offers.
    rc, out, err = run_child([PYTHON, "-m", "petscmpm", "-options_file",
                              "options/mms_vibration_3d.opts", "-mpm_monitor", "0", *extra])
    lines = [ln for ln in (out + err).splitlines() if "error" in ln.lower()]
    assert all_true(rc == 1 and len(lines) == 1 and expect in lines[0]), (rc, out, err)




def _column_2d_and_slab(shape):
    """The laterally confined column of options/scene_column.opts, explicit and linear
    elastic (nu = 0.3) for 0.2 s under sudden gravity, in 2D and as a 3D slab one cell
    thick with rollers on its z faces."""
    o2 = read_opts_file("scene_column.opts")
    for k in ("mpm_implicit_mode", "mpm_load_steps", "snes_rtol", "snes_atol", "ksp_type",
              "pc_type"):
        o2.pop(k)
    o2.update({"mpm_stepper": "explicit", "mpm_final_time": 0.2, "mpm_shape": shape,
               "body_soil_material": "linear_elastic"})
    o3 = {**o2, "mpm_dim": 3, "scene_domain": "0,0,0,0.125,1,0.0625",
          "body_soil_geometry": "box:0,0,0,0.125,1,0.0625", "mpm_gravity": "0,-10,0",
          "mpm_bc_zmin": "roller", "mpm_bc_zmax": "roller"}
    return o2, o3


def _twin_rows(s2, s3, f2, f3):
    """Rows of the gathered 2D fields f2 holding the twins of the 3D slab's particles f3
    (lattice ids: cell, then the ppc^dim sub-points), and whether every twin was found."""
    k, nc = s3.ppc, s2.grid.ncells
    id3 = f3["id"][:, 0]
    cell, sub = id3 // k**3, id3 % k**3  # 3D lattice ids -> their 2D twins' ids
    twin = ((cell % nc[0]) + ((cell // nc[0]) % nc[1]) * nc[0]) * k**2 + sub % k \
        + ((sub // k) % k) * k
    row = np.searchsorted(f2["id"][:, 0], twin)
    return row, bool(np.array_equal(f2["id"][np.minimum(row, len(f2["id"]) - 1), 0], twin))


@pytest.mark.parametrize("shape", ["ugimp", "bspline2"])
def test_a_2d_scene_run_as_a_3d_slab_with_rollers_gives_the_2d_answer(shape):
    # Claim (issue 21): a 2D scene run as a 3D slab one cell thick with rollers on the z
    # faces gives the 2D (plane-strain) answer: both node layers carry the same in-plane
    # velocity (the ppc particle layers are symmetric in z), so dv/dz = 0, v_z = 0 and every
    # 3D particle moves as its 2D twin.  Tolerance 1e-12 relative: round-off only (the
    # symmetric sums in another order; measured 2e-15 on 1 and 2 ranks).
    o2, o3 = _column_2d_and_slab(shape)
    s2, s3 = run_case(o2), run_case(o3)
    f2, f3 = s2.gather_fields(["x", "v", "stress"]), s3.gather_fields(["x", "v", "stress"])
    ok, worst = True, 0.0
    if COMM.rank == 0:
        row, same = _twin_rows(s2, s3, f2, f3)
        ok = s2.step_count == s3.step_count and same
        for name, cols in (("x", [0, 1]), ("v", [0, 1]), ("stress", [0, 1, 3, 4])):
            scale = np.abs(f2[name]).max()
            worst = max(worst, np.abs(f3[name][:, cols] - f2[name][row]).max() / scale)
        worst = max(worst, np.abs(f3["v"][:, 2]).max() / np.abs(f2["v"]).max())
    worst = COMM.bcast(worst)
    PETSc.Sys.Print(f"\nslab {shape}: max relative difference to 2D {worst:.2e}")
    assert all_true(ok and worst <= 1e-12), worst


def test_3d_scene_seeds_spheres_and_cylinders_and_installs_the_k0_stress():
    # Claims: (1) the 3D regions seed their lattice points: the particle volume of a sphere
    # (r = 4 h) and an upright cylinder (r = 2 h) is within the lattice's discretization
    # error of the exact volume (measured +1.5 % and +3.5 % at ppc 2; bound 5 %);
    # (2) the K0 stress of a 3D layer is the overburden sigma_zz = -rho g (H - z) and
    # sigma_xx = sigma_yy = K0 sigma_zz, exact on the lattice (round-off, 1e-12), in the
    # columns the bodies above do not load; on 2 ranks (z split: the upper rank holds none
    # of the layer and adds the weight of its columns).
    o = {"mpm_case": "scene", "mpm_dim": 3, "scene_domain": "0,0,0,0.5,0.25,1",
         "scene_bodies": "soil,ball,post", "body_soil_geometry": "box:0,0,0,0.5,0.25,0.5",
         "body_soil_material": "linear_elastic", "body_soil_nu": 0.25,
         "body_soil_density": 2000, "body_soil_k0": 0.5,
         "body_ball_geometry": "sphere:0.25,0.125,0.7,0.1", "body_ball_material": "neo_hookean",
         "body_post_geometry": "cylinder:0.1,0.1,0.5,0.9,0.05",
         "body_post_material": "neo_hookean", "scene_initial_stress": "k0",
         "mpm_gravity": "0,0,-10", "mpm_h": 0.025, "mpm_ppc": 2, "mpm_shape": "bspline2",
         "mpm_stepper": "explicit", "mpm_bc_zmin": "fixed"}
    sim = make_sim(o)
    with sim.particles.access("x", "stress", "vol0", "body") as (x, s, v, b):
        free = (np.hypot(x[:, 0] - 0.25, x[:, 1] - 0.125) > 0.1125) \
            & (np.hypot(x[:, 0] - 0.1, x[:, 1] - 0.1) > 0.0625)
        soil = (b[:, 0] == 0) & free
        zz = np.abs(s[soil, 8] + 2000 * 10 * (0.5 - x[soil, 2])).max(initial=0.0) / 1e4
        k0 = np.abs(s[soil][:, [0, 4]] - 0.5 * s[soil, 8][:, None]).max(initial=0.0) / 1e4
        vols = COMM.allreduce(np.array([v[b[:, 0] == 1, 0].sum(), v[b[:, 0] == 2, 0].sum(),
                                        float(soil.sum())]))
    rel = vols[:2] / np.array([4 / 3 * np.pi * 0.1**3, np.pi * 0.05**2 * 0.4]) - 1.0
    worst = COMM.allreduce(max(zz, k0), op=MAX)
    PETSc.Sys.Print(f"\nsphere/cylinder volume errors {rel}, K0 stress error {worst:.1e}")
    assert all_true(np.all(np.abs(rel) < 0.05) and worst <= 1e-12 and vols[2] > 0)


def test_3d_implicit_column_under_self_weight_converges_to_the_exact_solution():
    # Claim (issue 21): the implicit Newton-Krylov stepper runs in 3D (the 3D neo-Hookean
    # tangent): the w x w x l0 column on rollers under its weight has the exact uniaxial
    # solution sigma_zz = -rho g (l0 - Z) (cases/column.py); its stress error falls under
    # refinement (measured 2.16e-2, 6.53e-3, 2.14e-3 at h = 1/8, 1/16, 1/32: fitted rate
    # 1.67; bound 1.5) and equals the 2D column's (the same uniaxial problem on the same
    # lattice columns: measured agreement 1e-11; bound 1e-8 relative, Newton's tolerance).
    base = read_opts_file("column_self_weight.opts")
    hs = [1 / 8, 1 / 16, 1 / 32]
    e3 = [run_case({**base, "mpm_dim": 3, "mpm_h": h}).summary["errors"]["stress_normalised"]
          for h in hs]
    e2 = run_case({**base, "mpm_h": hs[-1]}).summary["errors"]["stress_normalised"]
    rate = fitted_rate(hs, e3)
    PETSc.Sys.Print(f"\n3D column stress errors {e3}, rate {rate:.2f}; 2D at h = 1/32: {e2}")
    assert all_true(rate >= 1.5 and abs(e3[-1] - e2) <= 1e-8 * e2), (e3, e2)


def test_3d_scene_restart_is_bit_identical():
    # Claim: checkpoints hold a 3D run: a neo-Hookean sphere falling onto an elastic layer
    # (a 3D scene, bspline2, APIC) stopped at step 10 and continued from its checkpoint
    # ends bit for bit where the uninterrupted 20-step run ends, on 2 ranks.
    d = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-3dck-") if COMM.rank == 0 else None)
    o = {"mpm_case": "scene", "mpm_dim": 3, "scene_domain": "0,0,0,0.5,0.5,0.5",
         "scene_bodies": "layer,ball", "body_layer_geometry": "box:0,0,0,0.5,0.5,0.125",
         "body_layer_material": "linear_elastic", "body_layer_E": 1e6,
         "body_ball_geometry": "sphere:0.25,0.25,0.3,0.1", "body_ball_material": "neo_hookean",
         "body_ball_E": 1e6, "body_ball_velocity": "0,0,-2", "mpm_gravity": "0,0,-9.81",
         "mpm_bc_zmin": "fixed", "mpm_h": 0.0625, "mpm_ppc": 2, "mpm_shape": "bspline2",
         "mpm_velocity_update": "apic", "mpm_final_time": 10.0, "mpm_checkpoint_interval": 10}
    names = ["x", "v", "stress", "F", "B"]
    full = run_case({**o, "mpm_max_steps": 20, "mpm_checkpoint": os.path.join(d, "a")})
    fa = COMM.bcast(full.gather_fields(names))
    run_case({**o, "mpm_max_steps": 10, "mpm_checkpoint": os.path.join(d, "b")})
    cont = run_case({**o, "mpm_max_steps": 20, "mpm_checkpoint": os.path.join(d, "c"),
                     "mpm_restart": os.path.join(d, "b-10.h5")})
    fc = COMM.bcast(cont.gather_fields(names))
    moved = float(np.abs(fa["x"] - fc["x"]).max()) if fa["x"].shape == fc["x"].shape else 1.0
    same = all(np.array_equal(fa[k], fc[k]) for k in fa) and cont.time == full.time
    assert all_true(same and cont.step_count == 20), moved


def _mc_state(n, E=1e6, nu=0.3, phi=30.0, psi=5.0, c=1e3):
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    p, s = math.radians(phi), math.radians(psi)
    prm = np.array([[c, math.sin(p), math.cos(p), math.sin(s), 1e300, c, p, 0.0, p]])
    return np.array([[lam, mu]]), prm


def test_3d_mohr_coulomb_return_is_the_plane_strain_one_in_plane_and_stays_on_the_surface():
    # Claims (the 3D principal return, materials/mohr_coulomb._update_3d): (1) under
    # plane-strain velocity gradients (no z row or column) it gives the 2D model's stresses,
    # sigma_zz and plastic strain (the 2D carries sigma_zz; measured 7e-16; bound 1e-12
    # relative: the eigenvectors from Jacobi against the closed form in plane);
    # (2) under general 3D gradients every yielding point ends on the surface f = 0
    # and none lies beyond it (measured |f| <= 1e-13 c; bound 1e-9 c; 17 % of the points
    # yield in the last step) with a symmetric stress.
    from petscmpm.materials.mohr_coulomb import _update, _update_3d

    rng = np.random.default_rng(1)
    n, dt = 200, 1e-3
    lame, prm = _mc_state(n)
    F2, F3 = np.tile(np.eye(2).reshape(-1), (n, 1)), np.tile(np.eye(3).reshape(-1), (n, 1))
    s2, szz, x2 = np.full((n, 4), -2e4), np.full((n, 1), -2e4), np.zeros((n, 1))
    s2[:, 1:3] = 0.0
    s3, x3 = np.zeros((n, 9)), np.zeros((n, 1))
    s3[:, [0, 4, 8]] = -2e4
    for _ in range(300):
        L2 = rng.normal(size=(n, 4)) * 2.0
        L3 = np.zeros((n, 9))
        L3[:, [0, 1, 3, 4]] = L2
        _update(L2, dt, lame, prm, F2, s2, szz, x2)
        _update_3d(L3, dt, lame, prm, F3, s3, x3)
    plane = max(np.abs(s3[:, [0, 1, 3, 4]] - s2).max(), np.abs(s3[:, 8] - szz[:, 0]).max()) \
        / np.abs(s2).max()
    for _ in range(300):
        before = x3.copy()
        _update_3d(rng.normal(size=(n, 9)) * 2.0, dt, lame, prm, F3, s3, x3)
    S = s3.reshape(-1, 3, 3)
    ev = np.linalg.eigvalsh(S)[:, ::-1]
    f = (ev[:, 0] - ev[:, 2]) + (ev[:, 0] + ev[:, 2]) * prm[0, 1] - 2 * prm[0, 0] * prm[0, 2]
    yielded = x3[:, 0] > before[:, 0]  # plastic in the last step: on the surface
    on = max(np.abs(f[yielded]).max(), f.max()) / prm[0, 0]
    sym = np.abs(S - S.transpose(0, 2, 1)).max() / np.abs(S).max()
    assert plane <= 1e-12 and x2.max() > 0 and yielded.mean() > 0.1 and on <= 1e-9 \
        and sym <= 1e-12, (plane, on, sym)


def test_spectral_decomposition_of_symmetric_tensors():
    # Claim: the Jacobi eigenvectors and eigenvalues (materials.spectral) reproduce the
    # tensor and numpy's eigenvalues to round-off, also for (nearly) repeated eigenvalues
    # (1e-12 of the norm); the closed form (Smith 1961), used only to find the clearly
    # elastic points, to 1e-7 (its acos is ill-conditioned at a double root: measured
    # 2.4e-9 for eigenvalues 1 +- 1e-9, 3; the return's margin is 1e-7).
    from petscmpm.materials.spectral import eigenvalues, jacobi

    rng = np.random.default_rng(3)
    mats = [rng.normal(size=(3, 3)) for _ in range(50)]
    mats = [0.5 * (m + m.T) for m in mats] + [np.diag([2.0, 2.0, -1.0]), np.eye(3) * 5.0,
                                              np.array([[1, 1e-9, 0], [1e-9, 1, 0], [0, 0, 3]])]
    worst = closed = 0.0
    for m in mats:
        ref = np.linalg.eigvalsh(m)[::-1]
        e = np.array(eigenvalues(m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2]))
        A, V = m.copy(), np.empty((3, 3))
        jacobi(A, V)
        back = V @ np.diag(np.diag(A)) @ V.T
        scale = np.abs(m).max()
        closed = max(closed, np.abs(e - ref).max() / scale)
        worst = max(worst, np.abs(np.sort(np.diag(A))[::-1] - ref).max() / scale,
                    np.abs(back - m).max() / scale, np.abs(V.T @ V - np.eye(3)).max())
    assert worst <= 1e-12 and closed <= 1e-7, (worst, closed)


def test_3d_granular_collapse_runs_out_as_the_experiments_scaling():
    # Claim (issue 21; Lube et al. 2004): the quarter-model collapse of a column of aspect
    # a = 0.5 (options/collapse_3d.opts: c = 0, phi = 30 deg, psi = 0, rough base) comes to
    # rest (kinetic energy < 2 % of the initial potential energy at 1 s) with a deposit of
    # run-out ratio (r_inf - r0)/r0 within 35 % of the experiments' 1.24 a = 0.62 (radius
    # of 99 % of the mass).  Measured at h = r0/5: 0.787 (+27 %), and 0.789 at h = r0/10:
    # the excess is the model's, not the mesh's (phi = 35 deg gives 0.662, +7 %;
    # docs/three_d.md has the study).
    opts = read_opts_file("collapse_3d.opts")
    opts.pop("mpm_monitor", None)
    s = run_case({**opts, "mpm_h": 0.02, "mpm_final_time": 1.0}).summary["collapse"]
    PETSc.Sys.Print(f"\ncollapse a = 0.5: {s}")
    assert all_true(abs(s["runout_ratio_experiment"] - 0.62) < 1e-12
                    and abs(s["runout_ratio_99"] / 0.62 - 1.0) < 0.35
                    and s["kinetic_over_potential"] < 0.02), s


def test_3d_balancing_changes_nothing_but_who_computes():
    # Claim (issue 21): the 3D collapse balanced every 10 steps (tolerance 1.05) ends with
    # the particle fields of the unbalanced run to round-off (1e-12, as in 2D), the rank
    # layout chosen among the 3D factorisations (the quarter column sits at x = y = 0: the
    # even z split leaves the upper rank nearly empty), and every rebalance leaves the
    # largest rank within 1.25 of the mean (one axis split: within one cell slab).
    opts = read_opts_file("collapse_3d.opts")
    opts.pop("mpm_monitor", None)
    opts.update({"mpm_h": 0.02, "mpm_final_time": 0.05})
    names = ["x", "v", "stress", "F"]
    plain = run_case(opts)
    ref = plain.gather_fields(names)
    bal = run_case({**opts, "mpm_balance_interval": "10", "mpm_balance_tolerance": "1.05"})
    got = bal.gather_fields(names)
    s = bal.summary["balance"]
    after = [h["after"] for h in s["history"] if h["after"] is not None]
    worst = 0.0
    if COMM.rank == 0:
        worst = max(float(np.abs(got[k] - ref[k]).max() / max(np.abs(ref[k]).max(), 1e-300))
                    for k in names)
    worst = COMM.bcast(worst)
    PETSc.Sys.Print(f"\n3D balance: {s['rebalances']} rebalances, before "
                    f"{s['history'][0]['imbalance']:.3f}, after {after}, difference {worst:.2e}, "
                    f"layout {bal.grid.da.getProcSizes()}")
    assert all_true(worst <= 1e-12 and bal.step_count == plain.step_count
                    and (COMM.size == 1 or (s["rebalances"] >= 1 and max(after) <= 1.25)))


def test_3d_tresca_is_the_plane_strain_principal_tresca_in_plane():
    # Claim: the 3D Tresca update (principal surface, strain-rate and softening factors of
    # s_u, tension cut-off on the mean stress) gives, under plane-strain velocity gradients,
    # the 2D model's principal-surface stresses, sigma_zz, plastic strain and shear strain
    # rate to round-off (1e-12 relative; the rate and softening effects on).
    from petscmpm.materials.tresca import _update_principal, _update_principal_3d

    rng = np.random.default_rng(5)
    n, dt = 200, 1e-3
    lame, _ = _mc_state(n)
    prm = np.array([[2e3, 0.1, 1e-2, 1.0 / 3.0, 0.5]])  # s_u, beta, rate_ref, 1/S_t, xi95
    F2, F3 = np.tile(np.eye(2).reshape(-1), (n, 1)), np.tile(np.eye(3).reshape(-1), (n, 1))
    s2, szz, s3 = np.zeros((n, 4)), np.zeros((n, 1)), np.zeros((n, 9))
    x2, x3, r2, r3 = (np.zeros((n, 1)) for _ in range(4))
    for _ in range(200):
        L2 = rng.normal(size=(n, 4)) * 2.0
        L3 = np.zeros((n, 9))
        L3[:, [0, 1, 3, 4]] = L2
        _update_principal(L2, dt, lame, prm, True, F2, s2, szz, x2, r2, 5e3, np.zeros((0, 1)))
        _update_principal_3d(L3, dt, lame, prm, True, F3, s3, x3, r3, 5e3)
    scale = np.abs(s2).max()
    worst = max(np.abs(s3[:, [0, 1, 3, 4]] - s2).max() / scale,
                np.abs(s3[:, 8] - szz[:, 0]).max() / scale, np.abs(x3 - x2).max(),
                np.abs(r3 - r2).max() / np.abs(r2).max())
    assert worst <= 1e-12 and x2.max() > 0, worst


def _box_mesh(path, lo, hi, n, kind):
    """A structured mesh of the box lo..hi, n cells a side: hexahedra, or each hexahedron
    as five tetrahedra (another split than the reader's six)."""
    import meshio

    axes = [np.linspace(lo[d], hi[d], n + 1) for d in range(3)]
    pts = np.stack(np.meshgrid(*axes[::-1], indexing="ij")[::-1], -1).reshape(-1, 3)
    node = lambda i, j, k: i + (n + 1) * (j + (n + 1) * k)  # noqa: E731
    hexes = np.array([[node(i, j, k), node(i + 1, j, k), node(i + 1, j + 1, k),
                       node(i, j + 1, k), node(i, j, k + 1), node(i + 1, j, k + 1),
                       node(i + 1, j + 1, k + 1), node(i, j + 1, k + 1)]
                      for k in range(n) for j in range(n) for i in range(n)])
    if kind == "hexahedron":
        cells = [("hexahedron", hexes)]
    else:
        five = ((0, 1, 3, 4), (1, 2, 3, 6), (1, 4, 5, 6), (3, 4, 6, 7), (1, 3, 4, 6))
        cells = [("tetra", np.concatenate([hexes[:, list(t)] for t in five]))]
    meshio.write(path, meshio.Mesh(pts, cells))


@pytest.mark.parametrize("kind", ["hexahedron", "tetra"])
def test_3d_mesh_region_seeds_the_lattice_points_of_its_cells(kind):
    # Claim: a body given as a 3D mesh (mesh:FILE, meshio; hexahedra or tetrahedra) seeds
    # exactly the lattice points of the box it meshes (the same
    # ids as the box:, on 2 ranks), and its volume is the box's.
    d = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-mesh3d-") if COMM.rank == 0 else None)
    path = os.path.join(d, f"box_{kind}.vtu")
    if COMM.rank == 0:
        _box_mesh(path, (0.1, 0.05, 0.0), (0.4, 0.3, 0.25), 3, kind)
    COMM.Barrier()
    base = {"mpm_case": "scene", "mpm_dim": 3, "scene_domain": "0,0,0,0.5,0.5,0.5",
            "scene_bodies": "b", "body_b_material": "linear_elastic", "mpm_h": 0.05,
            "mpm_ppc": 2, "mpm_shape": "linear", "mpm_stepper": "explicit"}
    ids = []
    for geom in ("box:0.1,0.05,0,0.4,0.3,0.25", f"mesh:{path}"):
        sim = make_sim({**base, "body_b_geometry": geom})
        f = sim.gather_fields(["x"])
        ids.append(COMM.bcast(None if f is None else f["id"][:, 0]))
    from petscmpm.geometry import parse

    vol = parse(f"mesh:{path}", 3, "body_b_geometry").area()
    assert all_true(np.array_equal(ids[0], ids[1]) and len(ids[0]) > 0
                    and abs(vol - 0.3 * 0.25 * 0.25) < 1e-12), (len(ids[0]), len(ids[1]), vol)


def test_3d_plastic_consistent_tangent_matches_finite_differences():
    # Claim: the 3D consistent tangent d sigma / d H of the principal return (Mohr-Coulomb
    # phi = 30, psi = 10 deg; Tresca) matches central differences (step 1e-7 in H: truncation
    # and round-off ~1e-9 of the elastic modulus) to 1e-6 of lambda + 2 mu at plastic states
    # on the main plane, on both edges and at the apex, elastic points, and near a triple
    # root, all in rotated (non-axis) eigenvector frames (measured 5e-12 .. 4e-10).
    from petscmpm.materials.mohr_coulomb import _trial_implicit_3d as mc3
    from petscmpm.materials.tresca import _trial_implicit_3d as tr3

    phi, psi = math.radians(30), math.radians(10)
    # parameter rows: MC [c, sin phi, cos phi, sin psi, T, c_r, phi_r, xi_r, phi];
    # Tresca [s_u, beta, rate_ref, 1/S_t, xi95] (S_t = 1: no softening)
    mc = np.array([[5e3, math.sin(phi), math.cos(phi), math.sin(psi), 1e300, 5e3, phi, 0.0,
                    phi]])
    tr = np.array([[5e3, 0.0, 1.0, 1.0, 1.0]])
    lam, mu = 1e7 * 0.3 / (1.3 * 0.4), 1e7 / 2.6
    lame = np.array([[lam, mu]])
    Q, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))

    def run(kernel, prm, S, H):
        out, xi, T = np.empty((1, 9)), np.zeros((1, 1)), np.empty((1, 81))
        kernel(H[None, :], lame, prm, S.reshape(1, 9), np.zeros((1, 1)), out, xi, T)
        return out[0], T[0].reshape(9, 9), xi[0, 0]

    states = {"plane": (-100e3, -200e3, -500e3), "edge s1 = s2": (-100e3, -101e3, -600e3),
              "edge s2 = s3": (-50e3, -300e3, -300e3), "apex": (50e3, 45e3, 40e3),
              "elastic": (-100e3, -104e3, -108e3), "triple": (-3e5, -3e5, -3e5 + 1.0)}
    errs, plastic = {}, {}
    for kname, kernel, prm in (("mc", mc3, mc), ("tresca", tr3, tr)):
        for name, sp in states.items():
            if kname == "tresca" and name == "apex":
                continue  # no apex: (50 - 40) / 2 kPa is exactly s_u, a kink
            S = Q @ np.diag(sp) @ Q.T
            _, T, xi = run(kernel, prm, S, np.zeros(9))
            fd = np.empty((9, 9))
            for j in range(9):
                dH = np.zeros(9)
                dH[j] = 1e-7
                fd[:, j] = (run(kernel, prm, S, dH)[0] - run(kernel, prm, S, -dH)[0]) / 2e-7
            errs[kname, name] = float(np.abs(T - fd).max() / (lam + 2 * mu))
            plastic[kname, name] = xi > 0
    expect_plastic = {k: k[1] not in ("elastic", "triple") for k in errs}
    PETSc.Sys.Print(f"\n3D tangent errors {max(errs.values()):.1e}")
    assert all_true(plastic == expect_plastic and max(errs.values()) < 1e-6), (errs, plastic)


def _implicit_cut(material, **extra):
    """The yielding vertical cut (options/scene_vertical_cut.opts) as 4 quasi-static
    implicit load steps of Mohr-Coulomb (c = 4 kPa, phi = 20 deg) or Tresca (s_u = 4 kPa),
    Newton to 1e-12 with GMRES + GAMG to 1e-13; ``extra`` options on top."""
    o = read_opts_file("scene_vertical_cut.opts")
    for k in ("body_clay_tresca_su", "scene_gravity_ramp", "mpm_damping", "mpm_cfl",
              "mpm_monitor"):
        o.pop(k)
    o.update({"body_clay_material": material, "mpm_stepper": "implicit",
              "mpm_implicit_mode": "quasistatic", "mpm_load_steps": 4, "mpm_final_time": 1,
              "ksp_type": "gmres", "ksp_gmres_restart": 200, "pc_type": "gamg",
              "ksp_rtol": 1e-13, "snes_rtol": 1e-12, "snes_atol": 1e-7,
              "scene_domain": "0,0,3,1.25", "mpm_h": 0.125})
    o.update({"body_clay_mc_c": 4000, "body_clay_mc_phi": 20} if material == "mohr_coulomb"
             else {"body_clay_tresca_su": 4000})
    o.update(extra)
    return o


@pytest.mark.parametrize("material", ["mohr_coulomb", "tresca"])
def test_3d_implicit_plasticity_as_a_slab_is_the_plane_strain_answer(material):
    # Claim (issue 21): the implicit stepper with the 3D consistent tangents of Mohr-Coulomb
    # and Tresca (principal surface) on the yielding vertical cut run as a slab one cell
    # thick with rollers repeats the plane-strain Newton history (rates to 1e-3, >= 1.7:
    # measured 1.88, 3.8 for Mohr-Coulomb and 2.42, 1.81, 1.76 for Tresca in 2D and 3D
    # alike; a wrong tangent drops them to ~1) and the plane-strain answer: positions,
    # stresses (sigma_zz the carried out-of-plane stress) and plastic strains to 1e-10
    # relative (two linear systems solved to Newton/Krylov tolerances 1e-12/1e-13;
    # measured 3e-14).
    from mpmtest import newton_rates

    o = _implicit_cut(material)
    o3 = {**o, "mpm_dim": 3, "scene_domain": "0,0,0,3,1.25,0.125",
          "body_clay_geometry": "box:0,0,0,2,1,0.125", "mpm_gravity": "0,-10,0",
          "mpm_bc_zmin": "roller", "mpm_bc_zmax": "roller"}
    if material == "tresca":
        o["body_clay_tresca_surface"] = "principal"  # 3D's only surface
    s2, s3 = run_case(o), run_case(o3)
    r2, r3 = newton_rates(s2.stepper.history, 4), newton_rates(s3.stepper.history, 4)
    names = ["x", "stress", "plastic_shear_strain"]
    f2, f3 = s2.gather_fields(names + ["stress_zz"]), s3.gather_fields(names)
    ok, worst = True, {}
    if COMM.rank == 0:
        row, ok = _twin_rows(s2, s3, f2, f3)
        for name, c3, a2 in (("x", [0, 1], f2["x"]), ("stress", [0, 1, 3, 4, 8],
                             np.hstack([f2["stress"], f2["stress_zz"]])),
                             ("plastic_shear_strain", [0], f2["plastic_shear_strain"])):
            worst[name] = float(np.abs(f3[name][:, c3] - a2[row]).max() / np.abs(a2).max())
        worst["plastic points"] = int((f2["plastic_shear_strain"] > 0).sum())
    ok, worst = COMM.bcast((ok, worst))
    PETSc.Sys.Print(f"\n{material} slab: rates {r2} / {r3}, differences {worst}")
    same_rates = len(r3) == len(r2) >= 2 and max(
        abs(a - b) for a, b in zip(r2, r3, strict=True)) <= 1e-3
    assert all_true(ok and same_rates and min(r3) >= 1.7 and worst["plastic points"] > 0
                    and max(v for k, v in worst.items() if k != "plastic points") <= 1e-10), (
        r2, r3, worst)


@pytest.mark.parametrize("material", ["mohr_coulomb", "tresca"])
def test_3d_implicit_plasticity_converges_quadratically_on_a_3d_cut(material):
    # Claim (issue 21): on a genuinely 3D failure (the vertical cut as a block 2 x 1 x 1 m
    # with a symmetry roller at z = 0 and free faces at x = 2 and z = 1, linear shapes),
    # where every eigenvector pair of the return's spin terms is active, Newton with the 3D
    # consistent tangent converges quadratically: rates >= 1.8 on the load steps with >= 4
    # iterations (measured 2.09, 2.67 for Mohr-Coulomb, 3.42, 2.07, 1.88 for Tresca).
    from mpmtest import newton_rates

    sim = run_case(_implicit_cut(material, mpm_shape="linear", mpm_dim=3,
                                 scene_domain="0,0,0,3,1.25,1.5",
                                 body_clay_geometry="box:0,0,0,2,1,1", mpm_gravity="0,-10,0",
                                 mpm_bc_zmin="roller"))
    rates = newton_rates(sim.stepper.history, 4)
    with sim.particles.access("plastic_shear_strain") as xi:
        plastic = COMM.allgather(int((xi > 0).sum()))
    PETSc.Sys.Print(f"\n3D cut {material}: Newton rates {rates}, plastic points {plastic}")
    assert all_true(len(rates) >= 2 and min(rates) >= 1.8 and min(plastic) > 0), (rates, plastic)
