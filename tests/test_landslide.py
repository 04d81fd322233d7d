"""The landslide case's measures (petscmpm/landslide.py) on a scene whose answer is known."""

from __future__ import annotations

import pytest
from mpmtest import all_true, make_sim, run_case
from petsc4py import PETSc

from petscmpm.errors import UserError

# a free elastic block translating at 1 m/s without gravity: every particle moves by t
BLOCK = {"mpm_case": "landslide", "mpm_dim": 2, "scene_domain": "0,0,10,2",
         "scene_bodies": "soil", "body_soil_geometry": "box:1,0.5,3,1.5",
         "body_soil_material": "linear_elastic", "body_soil_E": 1e6, "body_soil_nu": 0.3,
         "body_soil_density": 1000, "body_soil_velocity": "1,0", "mpm_h": 0.25,
         "mpm_ppc": 2, "mpm_shape": "linear", "mpm_final_time": 0.5,
         "landslide_crest": 2.0, "landslide_toe": 4.0}


def test_a_translating_block_has_the_known_retrogression_runout_and_speed():
    # Claim: a rigid translation by 0.5 m moves every particle (> 0.1 m), so the
    # retrogression is the crest minus the block's left particle row (x = 1.0625 at 2 x 2
    # particles per cell of 0.25 m: 0.9375 m), the run-out the right row's new position
    # minus the toe (2.9375 + 0.5 - 4 < 0: none), the moving mass's speed 1 m/s; the
    # block never comes to rest.  Free translation in MPM is exact to round-off (FLIP with
    # a uniform velocity): bounds 1e-9.
    s = run_case(BLOCK).summary["landslide"]
    PETSc.Sys.Print(f"\nlandslide: {s}")
    assert all_true(abs(s["retrogression_m"] - 0.9375) < 1e-9 and s["runout_m"] == 0.0
                    and abs(s["peak_velocity"] - 1.0) < 1e-9
                    and abs(s["max_displacement_m"] - 0.5) < 1e-9
                    and s["time_at_rest_s"] is None)


def test_runout_counts_from_the_toe_in_the_slope_direction():
    # Claim: with the toe at 3 m the right row reaches 2.9375 + 0.5 = 3.4375 (run-out
    # 0.4375 m); a slope facing -x (toe left of the crest) measures the other way: the
    # block moving away from its toe at x = 0.5 has no run-out and the retrogression is
    # the right row's reference position beyond the crest at 2 m: 0.9375 m.
    s = run_case({**BLOCK, "landslide_toe": 3.0}).summary["landslide"]
    r = run_case({**BLOCK, "landslide_toe": 0.5}).summary["landslide"]
    assert all_true(abs(s["runout_m"] - 0.4375) < 1e-9 and r["runout_m"] == 0.0
                    and abs(r["retrogression_m"] - 0.9375) < 1e-9), (s, r)


def test_landslide_bodies_leaves_a_body_out_of_every_measure():
    # Claim: with a second body (a block translating at 2 m/s beyond the toe) the measures
    # over both see its run-out and its speed; -landslide_bodies soil gives exactly the
    # one-block answer of the test above (the same 1e-9 bounds).
    two = {**BLOCK, "scene_bodies": "soil,pad", "body_pad_geometry": "box:6,0.5,7,1.5",
           "body_pad_material": "linear_elastic", "body_pad_E": 1e6, "body_pad_nu": 0.3,
           "body_pad_density": 1000, "body_pad_velocity": "2,0"}
    both = run_case(two).summary["landslide"]
    soil = run_case({**two, "landslide_bodies": "soil"}).summary["landslide"]
    assert all_true(both["runout_m"] > 2.0 and both["peak_velocity"] > 1.1
                    and abs(soil["retrogression_m"] - 0.9375) < 1e-9
                    and soil["runout_m"] == 0.0 and abs(soil["peak_velocity"] - 1.0) < 1e-9
                    and abs(soil["max_displacement_m"] - 0.5) < 1e-9), (both, soil)


@pytest.mark.parametrize("extra,needle", [
    ({"landslide_bodies": "soil,barrier"}, "-landslide_bodies: value 'soil,barrier' is not"),
    ({"landslide_crest": None}, "-landslide_crest"),
    ({"landslide_toe": 2.0}, "-landslide_toe: value 2 is not allowed"),
    ({"landslide_moved": 0}, "-landslide_moved"),
])
def test_bad_landslide_input_is_one_line(extra, needle):
    opts = {k: v for k, v in {**BLOCK, **extra}.items() if v is not None}
    with pytest.raises(UserError) as err:
        make_sim(opts)
    assert needle in str(err.value) and "\n" not in str(err.value), str(err.value)
