"""The fall cone and the quickness test (petscmpm/fall_cone.py, petscmpm/quickness.py):
axisymmetric free and prescribed rigid bodies in friction contact with Tresca clay."""

from __future__ import annotations

from mpmtest import all_true, read_opts_file, run_case
from petsc4py import PETSc


def _cone(h, **extra):
    opts = {**read_opts_file("fall_cone_30.opts"), "mpm_h": h, **extra}
    for k in ("mpm_summary", "cone_history", "mpm_monitor_seconds"):
        opts.pop(k)
    return opts


def test_fall_cone_stops_and_its_strength_approaches_the_model_under_refinement():
    # Claim: the 30 deg - 100 g cone dropped on clay of s_u,ref = 2757.6 Pa (w = 51 %)
    # stops (the depth at the end within 1 % of the largest, reached at 0.116, 0.085 and
    # 0.087 s; at 1 mm before 0.1 s: Hazell's 19.5 mm took about 0.1 s) and s_u,calc =
    # K m g / d^2 over s_u,model falls towards 1 as
    # h halves: measured (MUSL, uGIMP, node anti-locking, 2x2 per cell) 1.767, 1.179, 0.984
    # at h = 4, 2, 1 mm (depth 14.4, 17.6, 19.3 mm; Hazell 19.5 mm).  Bounds: the ratio
    # falls as h halves and is within 10 % of 1 at 1 mm (3 min on 2 ranks).
    ratios = []
    for h in (0.004, 0.002, 0.001):
        c = run_case(_cone(h)).summary["cone"]
        ratios.append(c["ratio"])
        stopped = abs(c["depth"] - c["depth_max"]) < 0.01 * c["depth_max"] \
            and c["time_of_depth_max"] < (0.1 if h == 0.001 else 0.13)
        PETSc.Sys.Print(f"\nfall cone h = {h}: {c}")
        assert all_true(stopped), c
    assert all_true(ratios[2] < ratios[1] < ratios[0] and abs(ratios[2] - 1.0) < 0.1), ratios


def test_quickness_grows_with_the_water_content_and_the_rate_effect_shortens_the_runout():
    # Claim (seed Fig. 31-32): at h = 10 mm a stiff clay (w = 24 %, s_u = 2163 Pa > 1 kPa)
    # stands (Q < 15 %, the seed's threshold) and a softer one (w = 30 %, 407 Pa) slumps
    # more; at w = 30 % the rate effect shortens the run-out: beta = 0.17 less than 0.
    # Measured: Q = 0.0006 (24 %), 0.309 (30 %); run-out 30.1 mm (beta 0), 27.3 mm (0.06),
    # 22.9 mm (0.17).  (w = 35 %, 129 Pa, is not tested: particles at the base next to
    # the axis are thrown out of the grid at t = 0.78 s with anti-locking; docs/contact.md.)
    def run(w=30, beta=0.06, E=2.0278e5, rho=1919.0):
        opts = {**read_opts_file("quickness.opts"), "mpm_h": 0.01,
                "body_clay_tresca_water_content": w, "body_clay_tresca_beta": beta,
                "body_clay_E": E, "body_clay_density": rho}
        for k in ("mpm_summary", "mpm_monitor_seconds"):
            opts.pop(k)
        if beta == 0:
            opts.pop("body_clay_tresca_rate_ref")
        return run_case(opts).summary["quickness"]

    # E = 2 x 167 s_u (1 + nu), rho from eq. 75
    stiff, soft = run(w=24, E=1.0763e6, rho=2008.6), run()
    beta0, beta17 = run(beta=0.0), run(beta=0.17)
    PETSc.Sys.Print(f"\nquickness: w 24 % {stiff}\nw 30 % {soft}\nbeta 0 {beta0}\n"
                    f"beta 0.17 {beta17}")
    assert all_true(stiff["Q"] < 0.15 and soft["Q"] > stiff["Q"] + 0.1
                    and beta17["runout"] < beta0["runout"])
