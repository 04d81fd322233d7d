"""What the plane-strain elasto-plastic models (Tresca, Mohr-Coulomb) share: the carried
out-of-plane stress and accumulated plastic shear strain, a parameter row per particle
(or one for all), the elastic energy, and the implicit trial / tangent / commit around a
model's own numba kernel

    trial_kernel(H, lame, params, stress_n, szz_n, xi_n, stress, szz, xi, tangent)

(small strain: trial sigma^n + C : sym(H), the model's return, d sigma / d H in (n, 16));
in 3D ``trial_kernel_3d(H, lame, params, stress_n, xi_n, stress, xi, tangent)`` on the full
stress (n, 9) with the tangent (n, 81).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm.errors import UserError
from petscmpm.materials import implicit_kernels as ik
from petscmpm.materials.base import ElasticBase, _constant, row
from petscmpm.particles import REAL


@nb.njit(cache=True, inline="always")
def young_poisson(lame, p):
    """(E, nu) of particle p's Lame row: E = mu (3 lambda + 2 mu) / (lambda + mu),
    nu = lambda / (2 (lambda + mu))."""
    q = row(lame, p)
    lam, mu = lame[q, 0], lame[q, 1]
    return mu * (3.0 * lam + 2.0 * mu) / (lam + mu), lam / (2.0 * (lam + mu))


@nb.njit(cache=True)
def elastic_energy(vol0, stress, szz, lame):
    """Elastic energy sum_p V_p^0 ((1 + nu) sigma:sigma - nu (tr sigma)^2) / (2 E), 3D, with
    E = mu (3 lambda + 2 mu) / (lambda + mu), nu = lambda / (2 (lambda + mu))."""
    e = 0.0
    for p in range(stress.shape[0]):
        E, nu = young_poisson(lame, p)
        sx, sxy, sy, sz = stress[p, 0], stress[p, 1], stress[p, 3], szz[p, 0]
        ss = sx * sx + sy * sy + sz * sz + 2.0 * sxy * sxy
        t = sx + sy + sz
        e += vol0[p, 0] * ((1.0 + nu) * ss - nu * t * t) / (2.0 * E)
    return e


@nb.njit(cache=True)
def elastic_energy_3d(vol0, stress, lame):
    """``elastic_energy`` of a full 3D stress (n, 9)."""
    e = 0.0
    for p in range(stress.shape[0]):
        E, nu = young_poisson(lame, p)
        ss = 0.0
        for a in range(9):
            ss += stress[p, a] * stress[p, a]
        t = stress[p, 0] + stress[p, 4] + stress[p, 8]
        e += vol0[p, 0] * ((1.0 + nu) * ss - nu * t * t) / (2.0 * E)
    return e


class PlanePlastic(ElasticBase):
    """Base of the plane-strain plastic models; subclasses set ``params_field`` (the name
    of their per-particle parameter rows), ``_row()`` and ``trial_kernel``."""

    dims = (2,)  # plane-strain returns (petscmpm.dimensions)

    filtered_state = ("F",)
    small_strain = True  # the implicit internal force uses sigma itself (no P_Delta)
    params_field = ""
    elastic_parameters = {"E", "nu", "density"}

    def check_dim(self, reader, dim):
        """The dimensions of the model (a scene's body builds it without the -mpm_material
        check of petscmpm.dimensions)."""
        if dim not in self.dims:
            raise UserError(f"option -mpm_material: value '{self.name}' is not allowed with "
                            f"-mpm_dim {dim}; the model runs in "
                            + " or ".join(f"{d}D" for d in self.dims))

    def own_fields(self):
        # the out-of-plane stress of plane strain (3D carries it in the stress itself)
        out = [("stress_zz", 1, REAL)] if self.dim == 2 else []
        out += [("plastic_shear_strain", 1, REAL)]
        if self.profiled - self.elastic_parameters:
            out.append((self.params_field, self._row().shape[1], REAL))
        return out

    def parameters(self, rows):
        """(m, k) parameter rows: one per particle if profiled, else one for all."""
        if self.profiled - self.elastic_parameters:
            return rows.access(self.params_field)
        return _constant(self._row())

    def initialize(self, particles):
        """Start unstressed (a scene installs K0 or gravity-loads)."""

    def strain_energy(self, particles) -> float:
        if self.dim == 3:
            with particles.access("vol0", "stress") as (v0, s), self.lame(particles) as lame:
                return elastic_energy_3d(v0, s, lame)
        with particles.access("vol0", "stress", "stress_zz") as (v0, s, szz), \
                self.lame(particles) as lame:
            return elastic_energy(v0, s, szz, lame)

    # ------------------------------------------------------------- implicit
    def _committed(self):
        """(particle field, implicit state key) of what a load step commits; plane strain
        adds the out-of-plane stress (3D carries it in the stress)."""
        out = [("F", "F"), ("stress", "stress"), ("plastic_shear_strain", "xi")]
        return out + ([("stress_zz", "szz")] if self.dim == 2 else [])

    def trial(self, particles, H, state):
        n = H.shape[0]
        if state.get("plastic_n") != n:  # the tangent (n, dim^4)
            state.update(plastic_n=n, xi=np.zeros((n, 1)), tangent=np.zeros((n, self.dim**4)),
                         **({"szz": np.zeros((n, 1))} if self.dim == 2 else {}))
        names = [f for f, _ in self._committed()]
        with particles.access(*names) as arrays, self.lame(particles) as lame, \
                self.parameters(particles) as prm:
            f = dict(zip(names, arrays, strict=True))
            ik.trial_kinematics(H, f["F"], state["F"])
            if self.dim == 3:
                self.trial_kernel_3d(H, lame, prm, f["stress"], f["plastic_shear_strain"],
                                     state["stress"], state["xi"], state["tangent"])
            else:
                self.trial_kernel(H, lame, prm, f["stress"], f["stress_zz"],
                                  f["plastic_shear_strain"], state["stress"], state["szz"],
                                  state["xi"], state["tangent"])

    def tangent(self, particles, H, state, out):
        out[:] = state["tangent"]

    def commit(self, particles, state):
        pairs = self._committed()
        with particles.access(*[f for f, _ in pairs]) as arrays:
            for a, (_, key) in zip(arrays, pairs, strict=True):
                a[:] = state[key]
            return
        with particles.access("F", "stress", "stress_zz", "plastic_shear_strain") as (
                F, s, szz, xi):
            F[:] = state["F"]
            s[:] = state["stress"]
            szz[:] = state["szz"]
            xi[:] = state["xi"]
