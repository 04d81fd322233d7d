"""Generalized vortex MMS (seed §5.4.3): the manufactured solution is verified by convergence."""

from __future__ import annotations

from mpmtest import all_true, fitted_rate, read_opts_file, run_case
from petsc4py import PETSc

VORTEX = read_opts_file("mms_vortex.opts")
VORTEX.pop("mpm_monitor")


def blows_up(opts):
    """True if the run stops with a blow-up error (J <= 0, non-finite state)."""
    from petscmpm.errors import BlowUpError

    try:
        run_case(opts)
    except BlowUpError:
        return True
    return False


def test_vortex_small_rotation_converges_at_second_order_with_an_intact_ring():
    # Claim: with A = 0.05 rad (no extreme distortion) CPDI1's displacement error falls at
    # second order (measured 1.05e-2, 2.2e-3, 5.9e-4 for h = 1/8, 1/16, 1/32: rate 2.07; the
    # 1.8 threshold leaves room for the coarse grid, 4 cells across the ring) and no particle
    # leaves the ring's band widened by two particle spacings (ring_integrity = 1).
    hs = [0.125, 0.0625, 0.03125]
    runs = [run_case({**VORTEX, "mms_amplitude": 0.05, "mpm_h": h}).summary["errors"]
            for h in hs]
    errs = [r["displacement_rms"] for r in runs]
    rate = fitted_rate(hs, errs)
    PETSc.Sys.Print(f"\nvortex A = 0.05: errors {errs}, rate {rate:.2f}")
    assert all_true(rate >= 1.8 and all(r["ring_integrity"] == 1.0 for r in runs))


def test_vortex_full_rotation_cpdi2_keeps_the_ring_linear_mpm_does_not():
    # Claim (seed Fig. 97): at A = 1 rad and h = 0.125 m CPDI2 keeps every particle in the
    # ring's band (ring_integrity = 1, measured 1.0), uGIMP throws particles out (0.994)
    # and linear MPM inverts a particle before t = 1 s (blow-up error).
    base = {**VORTEX, "mpm_h": 0.125}
    cpdi2 = run_case({**base, "mpm_shape": "cpdi2", "mpm_cpdi_reach": 4}).summary["errors"]
    ugimp = run_case({**base, "mpm_shape": "ugimp"}).summary["errors"]
    linear_failed = blows_up({**base, "mpm_shape": "linear"})
    PETSc.Sys.Print(f"\nring integrity: cpdi2 {cpdi2['ring_integrity']}, ugimp "
                    f"{ugimp['ring_integrity']}, linear blew up: {linear_failed}")
    assert all_true(cpdi2["ring_integrity"] == 1.0 and ugimp["ring_integrity"] < 1.0
                    and linear_failed)


def test_vortex_cpdi1_keeps_the_ring_at_three_quarters_of_a_radian_where_linear_mpm_fails():
    # Claim (issue 3, seed Fig. 97-98): at h = 0.125 m CPDI1 keeps every particle in the
    # ring's band (ring_integrity = 1, measured 1.0 at A = 0.5 and 0.75 rad) where linear
    # MPM inverts a particle (J <= 0, step 57 at A = 0.75).  At the full A = 1 rad CPDI1's
    # parallelograms (stretched by the shear gamma ~ 6.75 into straight chords 1.7 cells
    # long across a curved flow) lose 11 % of the particles -- 0.89, whatever the time
    # step (0.1 or 0.02 h/c), ppc (3: 0.83) or velocity update (PIC: 0.875); 0.968 at
    # h = 0.0625 -- and only CPDI2 keeps the ring there (test above; docs/cases.md).
    base = {**VORTEX, "mpm_h": 0.125, "mms_amplitude": 0.75}
    cpdi1 = run_case({**base, "mpm_shape": "cpdi1", "mpm_cpdi_reach": 4}).summary["errors"]
    linear_failed = blows_up({**base, "mpm_shape": "linear"})
    PETSc.Sys.Print(f"\nA = 0.75: cpdi1 ring integrity {cpdi1['ring_integrity']}, linear "
                    f"blew up: {linear_failed}")
    assert all_true(cpdi1["ring_integrity"] == 1.0 and linear_failed)
