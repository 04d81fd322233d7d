"""Small-strain linear elasticity in rate form.

eps += dt sym(L),  sigma = sigma_0 + lambda tr(eps) I + 2 mu eps  (plane strain in 2D, 3D in 3D),
with the initial stress sigma_0 of a prestressed scene (zero otherwise).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm.materials import implicit_kernels as ik
from petscmpm.materials.base import ElasticBase, _constant, row
from petscmpm.particles import REAL
from petscmpm.transfer import update_f_row

_NONE = np.zeros((0, 1))  # no hoop pair (plane strain)


def _update(L, dt, lame, F, eps, stress0, stress, ezz, szz):
    """F <- (I + dt L) F, eps += dt sym(L), sigma = sigma_0 + lambda tr(eps) I + 2 mu eps,
    in one pass; ``lame`` rows [lambda, mu] (one, or one per particle), ``stress0`` (n, dd)
    or empty.  Axisymmetric: ``ezz``, ``szz`` (n, 1) the hoop strain and stress, with
    eps_tt += dt L[:, 4] and tr(eps) including it; plane: (0, 1) arrays."""
    # a kernel per dimension, the dimension a compile-time constant: numba unrolls the
    # component loops (2x faster than with dim a run-time value); only one is compiled
    {1: _update_1d, 4: _update_2d, 9: _update_3d}[eps.shape[1]](L, dt, lame, F, eps, stress0,
                                                                stress, ezz, szz)


@nb.njit(cache=True)
def _update_1d(L, dt, lame, F, eps, stress0, stress, ezz, szz):
    _update_dim(1, L, dt, lame, F, eps, stress0, stress, ezz, szz)


@nb.njit(cache=True)
def _update_2d(L, dt, lame, F, eps, stress0, stress, ezz, szz):
    _update_dim(2, L, dt, lame, F, eps, stress0, stress, ezz, szz)


@nb.njit(cache=True)
def _update_3d(L, dt, lame, F, eps, stress0, stress, ezz, szz):
    _update_dim(3, L, dt, lame, F, eps, stress0, stress, ezz, szz)


@nb.njit(inline="always")
def _update_dim(dim, L, dt, lame, F, eps, stress0, stress, ezz, szz):
    n = eps.shape[0]
    dd = dim * dim
    Fn = np.empty(dd)
    pre = stress0.shape[0] == n and n > 0
    hoop = ezz.shape[0] == n and n > 0
    for p in range(n):
        q = row(lame, p)
        lam, mu = lame[q, 0], lame[q, 1]
        if dt != 0.0:
            update_f_row(L, dt, F, p, dim, Fn)
            for a in range(dim):
                for b in range(dim):
                    eps[p, a * dim + b] += 0.5 * dt * (L[p, a * dim + b] + L[p, b * dim + a])
            if hoop:
                ezz[p, 0] += dt * L[p, dd]
        tr = 0.0
        for a in range(dim):
            tr += eps[p, a * dim + a]
        if hoop:
            tr += ezz[p, 0]
            szz[p, 0] = lam * tr + 2.0 * mu * ezz[p, 0]
        for a in range(dd):
            stress[p, a] = 2.0 * mu * eps[p, a]
        for a in range(dim):
            stress[p, a * dim + a] += lam * tr
        if pre:
            for a in range(dd):
                stress[p, a] += stress0[p, a]


@nb.njit(cache=True)
def _energy(vol0, eps, stress0, stress, ezz, szz):
    """sum_p V_p^0 (sigma + sigma_0):eps / 2 (seed eq. 99, small strain: the elastic
    energy plus the work of the initial stress sigma_0; the hoop pair when given)."""
    e = 0.0
    pre = stress0.shape[0] == eps.shape[0]
    hoop = ezz.shape[0] == eps.shape[0]
    for p in range(eps.shape[0]):
        s = szz[p, 0] * ezz[p, 0] if hoop else 0.0
        for a in range(eps.shape[1]):
            s += (stress[p, a] + (stress0[p, a] if pre else 0.0)) * eps[p, a]
        e += 0.5 * vol0[p, 0] * s
    return e


class LinearElastic(ElasticBase):
    name = "linear_elastic"
    small_strain = True  # the implicit internal force uses sigma itself (no P_Delta)
    filtered_state = ("strain", "F")
    total_form = True
    axisymmetric_capable = True
    hoop = False  # set by petscmpm.axisymmetry: carry the hoop strain and stress

    def own_fields(self):
        out = [("strain", self.dim * self.dim, REAL)]
        if self.hoop:
            out += [("strain_zz", 1, REAL), ("stress_zz", 1, REAL)]
        return out

    def _hoop(self, particles):
        if self.hoop:
            return particles.access("strain_zz", "stress_zz")
        return _constant((_NONE, _NONE))

    def update(self, particles, L, dt):
        """F, strain and stress from the velocity gradient L (None: stress from the strain)."""
        with particles.access("F", "strain", "stress") as (F, eps, s), \
                self.lame(particles) as lame, self.stress0(particles) as s0, \
                self._hoop(particles) as (ezz, szz):
            _update(eps if L is None else L, dt if L is not None else 0.0, lame, F, eps, s0, s,
                    ezz, szz)

    def strain_energy(self, particles) -> float:
        with particles.access("vol0", "strain", "stress") as (v0, eps, s), \
                self.stress0(particles) as s0, self._hoop(particles) as (ezz, szz):
            return _energy(v0, eps, s0, s, ezz, szz)

    # ------------------------------------------------------------- implicit
    def trial(self, particles, H, state):
        with particles.access("F", "strain") as (F, eps):
            ik.trial_kinematics(H, F, state["F"])
            if "strain" not in state or state["strain"].shape != eps.shape:
                state["strain"] = np.empty_like(eps)
            with self.lame(particles) as lame, self.stress0(particles) as s0:
                ik.linear_elastic_trial(H, eps, lame, s0, state["strain"], state["stress"])

    def tangent(self, particles, H, state, out):
        with self.lame(particles) as lame:
            ik.linear_elastic_tangent(H.shape[0], self.dim, lame, out)

    def commit(self, particles, state):
        with particles.access("F", "stress", "strain") as (F, s, eps):
            F[:] = state["F"]
            s[:] = state["stress"]
            eps[:] = state["strain"]
