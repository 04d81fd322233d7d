"""A material per body: one constitutive model for each body of a scene.

The particles of a rank are kept grouped by their integer field ``body``
(``Particles.group_by_body``), so body b's particles are the contiguous rows
``body_start[b]:body_start[b+1]`` of every field.  Each material is handed a
:class:`ParticleRange`, a view of the swarm restricted to those rows, and runs its own
numba kernels on contiguous slices: no Python loop over particles, no copies, no masks.
The steppers see one object with the interface of a single material.
"""

from __future__ import annotations

import contextlib

import numpy as np


class ParticleRange:
    """The rows [start, stop) of a :class:`~petscmpm.particles.Particles`, with its
    ``access`` interface (zero-copy sliced views)."""

    def __init__(self, particles, start, stop):
        self.particles = particles
        self.start, self.stop = start, stop
        self.dim = particles.dim
        self.fields = particles.fields
        self.comm = particles.comm

    @property
    def local_size(self):
        return self.stop - self.start

    def has(self, name):
        return self.particles.has(name)

    @contextlib.contextmanager
    def access(self, *names):
        with self.particles.access(*names) as views:
            if len(names) == 1:
                yield views[self.start:self.stop]
            else:
                yield [v[self.start:self.stop] for v in views]


def _rows(a, r0, r1):
    return None if a is None else a[r0:r1]


class MaterialSet:
    """Materials of bodies 0..B-1; every call is dispatched to each body's rows."""

    def __init__(self, names, materials):
        self.body_names = tuple(names)
        self.materials = tuple(materials)
        self.name = "+".join(dict.fromkeys(m.name for m in self.materials))
        self.dim = self.materials[0].dim
        self.density = min(m.density for m in self.materials)
        self.small_strain = all(getattr(m, "small_strain", False) for m in self.materials)
        self.filtered_state = tuple(dict.fromkeys(
            f for m in self.materials for f in m.filtered_state))
        if all(hasattr(m, "trial") for m in self.materials):  # implicit capable
            self.trial, self.tangent, self.commit = self._trial, self._tangent, self._commit
        self._substates = [{} for _ in self.materials]

    def __iter__(self):
        return iter(self.materials)

    def ranges(self, particles):
        """(material, ParticleRange) per body, on this rank."""
        for b, m in enumerate(self.materials):
            r0, r1 = particles.body_range(b)
            yield m, ParticleRange(particles, r0, r1)

    # ------------------------------------------------------------ queries
    def wave_speed(self) -> float:
        """The largest P-wave speed over the bodies (the explicit time step's)."""
        return max(m.wave_speed() for m in self.materials)

    @property
    def dilation_model(self):
        return any(m.dilation_model for m in self.materials)

    def wave_dilation(self, particles) -> float:
        """The largest of the bodies' dilations of the wave speed (ElasticBase)."""
        return max([1.0] + [m.wave_dilation(rows) for m, rows in self.ranges(particles)
                            if rows.local_size])

    def fields(self):
        out = []
        for m in self.materials:
            out += [f for f in m.fields() if f not in out]
        return out

    def describe(self) -> dict:
        return {"model": self.name, "bodies": {n: m.describe() for n, m in
                                               zip(self.body_names, self.materials, strict=True)}}

    def implicit_error(self):
        for n, m in zip(self.body_names, self.materials, strict=True):
            if not hasattr(m, "trial"):
                return (f"option -body_{n}_material: value '{m.name}' is not allowed with "
                        "-mpm_stepper implicit (no consistent tangent); use explicit or genalpha")
            why = getattr(m, "implicit_error", lambda: None)()
            if why:
                return why
        return None

    # ------------------------------------------------------------ updates
    def adopt_grid(self, h):
        for m in self.materials:
            m.adopt_grid(h)

    def initialize(self, particles):
        for m, rows in self.ranges(particles):
            m.initialize(rows)

    def adopt(self, particles, missing):
        for m, rows in self.ranges(particles):
            m.adopt(rows, missing)

    def update(self, particles, L, dt):
        for m, rows in self.ranges(particles):
            m.update(rows, _rows(L, rows.start, rows.stop), dt)

    def strain_energy(self, particles) -> float:
        return float(sum(m.strain_energy(rows) for m, rows in self.ranges(particles)))

    def body_strain_energies(self, particles):
        return np.array([m.strain_energy(rows) for m, rows in self.ranges(particles)])

    # ------------------------------------------------------------ implicit
    def _sub(self, b, rows, state):
        """Body b's state dict: its own entries, plus row views of the shared F/stress."""
        sub = self._substates[b]
        for key in ("F", "stress"):
            sub[key] = state[key][rows.start:rows.stop]
        return sub

    def _trial(self, particles, H, state):
        for b, (m, rows) in enumerate(self.ranges(particles)):
            m.trial(rows, H[rows.start:rows.stop], self._sub(b, rows, state))

    def _tangent(self, particles, H, state, out):
        for b, (m, rows) in enumerate(self.ranges(particles)):
            m.tangent(rows, H[rows.start:rows.stop], self._sub(b, rows, state),
                      out[rows.start:rows.stop])

    def _commit(self, particles, state):
        for b, (m, rows) in enumerate(self.ranges(particles)):
            m.commit(rows, self._sub(b, rows, state))
