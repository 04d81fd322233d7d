"""Generic-in-dimension kernels against dimension-specific ones (issue 21: "no
dimension-specific copy of a kernel where one generic kernel in dim is as fast").

    .venv/bin/python tools/dim_kernels.py [--particles 1000000] [--repeat 5]

(1) The linear-elastic update (F, strain, stress of every particle): one source,
``linear_elastic._update_dim``, compiled with the dimension a compile-time constant (what
the code runs) against the same source with the dimension a run-time argument.
(2) Mohr-Coulomb in plane strain: the plane return the code runs (``mohr_coulomb._update``,
in-plane closed-form eigenvalues) against the 3D principal return (``_update_3d``, Jacobi
eigenvectors at yielding points) applied to the same plane-strain states embedded in 3D
(tests/test_3d.py checks both give the same stresses to 7e-16) -- could the 3D return
replace the plane one?  States: a uniform random stress field scaled so that about half
the points yield in the step.
Best of ``--repeat`` runs each, one core, time per particle.
"""

from __future__ import annotations

import argparse
import math
import time

import numba as nb
import numpy as np

from petscmpm.materials import linear_elastic as le
from petscmpm.materials import mohr_coulomb as mc


@nb.njit(cache=True)
def _update_runtime_dim(dim, L, dt, lame, F, eps, stress0, stress, ezz, szz):
    """linear_elastic._update_dim with ``dim`` a run-time value."""
    le._update_dim(dim, L, dt, lame, F, eps, stress0, stress, ezz, szz)


def best(fn, reset, repeat):
    out = []
    for _ in range(repeat):
        reset()
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return min(out)


def elastic(n, repeat):
    rng = np.random.default_rng(0)
    lame = np.array([[5.77e6, 3.85e6]])
    rows = []
    for dim in (2, 3):
        dd = dim * dim
        L = rng.normal(scale=1e-2, size=(n, dd))
        F0 = np.tile(np.eye(dim).reshape(-1), (n, 1))
        F, eps, stress = F0.copy(), np.zeros((n, dd)), np.zeros((n, dd))
        empty = np.zeros((0, dd))
        e1 = np.zeros((0, 1))

        def reset(F=F, F0=F0, eps=eps):
            F[:] = F0
            eps[:] = 0.0

        kern = {2: le._update_2d, 3: le._update_3d}[dim]
        args = (L, 1e-3, lame, F, eps, empty, stress, e1, e1)
        kern(*args)
        _update_runtime_dim(dim, *args)
        t_const = best(lambda k=kern, a=args: k(*a), reset, repeat)
        t_run = best(lambda d=dim, a=args: _update_runtime_dim(d, *a), reset, repeat)
        rows.append((f"linear-elastic update, {dim}D", t_const / n * 1e9, t_run / n * 1e9))
    return rows


def mohr_coulomb(n, repeat):
    rng = np.random.default_rng(1)
    E, nu = 1e7, 0.3
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    lame = np.array([[lam, mu]])
    phi = math.radians(30)
    prm = np.array([[1e3, math.sin(phi), math.cos(phi), 0.0, mc.NO_CUTOFF, 1e3, phi, 0.0,
                     phi]])
    # plane-strain states: sigma_xx, sigma_yy, sigma_xy, sigma_zz around a mean of -50 kPa
    s = rng.normal(scale=1.6e4, size=(n, 4))
    s[:, :2] -= 5e4
    s[:, 3] = 0.5 * (s[:, 0] + s[:, 1])
    L2 = rng.normal(scale=1e-2, size=(n, 4))
    st2 = np.column_stack([s[:, 0], s[:, 2], s[:, 2], s[:, 1]])
    szz = s[:, 3:4].copy()
    L3 = np.zeros((n, 9))
    L3[:, [0, 1, 3, 4]] = L2
    st3 = np.zeros((n, 9))
    st3[:, [0, 1, 3, 4]] = st2
    st3[:, 8] = szz[:, 0]
    F2, F3 = np.tile(np.eye(2).reshape(-1), (n, 1)), np.tile(np.eye(3).reshape(-1), (n, 1))
    work = {k: v.copy() for k, v in dict(F2=F2, F3=F3, st2=st2, st3=st3, szz=szz).items()}
    xi2, xi3 = np.zeros((n, 1)), np.zeros((n, 1))

    def reset():
        for k, v in dict(F2=F2, F3=F3, st2=st2, st3=st3, szz=szz).items():
            work[k][:] = v
        xi2[:] = 0.0
        xi3[:] = 0.0

    dt = 1e-3

    def plane():
        mc._update(L2, dt, lame, prm, work["F2"], work["st2"], work["szz"], xi2)

    def three():
        mc._update_3d(L3, dt, lame, prm, work["F3"], work["st3"], xi3)

    reset()
    plane()
    three()
    reset()
    plane()
    three()
    yielded = float((xi2 > 0).mean())
    diff = float(np.abs(work["st3"][:, [0, 1, 3, 4]] - work["st2"]).max() / np.abs(st2).max())
    t2 = best(plane, reset, repeat)
    t3 = best(three, reset, repeat)
    return [(f"Mohr-Coulomb plane strain ({yielded:.0%} yield; 3D - plane {diff:.0e})",
             t2 / n * 1e9, t3 / n * 1e9)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--particles", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    print("| kernel | what the code runs [ns/particle] | the generic alternative "
          "[ns/particle] | ratio |")
    print("|---|---|---|---|")
    for name, t_code, t_alt in elastic(a.particles, a.repeat) + mohr_coulomb(a.particles,
                                                                             a.repeat):
        print(f"| {name} | {t_code:.1f} | {t_alt:.1f} | {t_alt / t_code:.2f} |", flush=True)


if __name__ == "__main__":
    main()
