"""A landslide scene ``-mpm_case landslide``: a scene (bodies, profiles, stages,
excavation) that measures what a landslide study reports.

The slope is described by the x of its initial crest and toe (``-landslide_crest``,
``-landslide_toe``): the slope faces the toe (s = sign(toe - crest)).  Displacements are
measured from the reference positions ``x_ref``: the positions when the excavation happens
(the trigger), or at the start of the stage when the stage has none.  After every step, over
all particles (collective, no gather):

    moved        |x - x_ref| > d_moved (``-landslide_moved``, 0.1 m)
    retrogression = max over moved particles of s (crest - x_ref,x), at least 0: how far
                    inland of the initial crest the failure reached
    runout       = max over moved particles of s (x - toe), at least 0: how far beyond the
                    initial toe the debris went
    speed of the moving mass = mass-weighted mean |v| of the moved particles; its largest
                    value in time is ``peak_velocity``, the largest particle speed
                    ``peak_particle_speed``
    at rest      = the first time, after the moving mass has reached its peak, when every
                    particle is slower than ``-landslide_rest_speed`` (0.01 m/s);
                    ``time_at_rest_s`` counts from the reference time (None until then)

    stress oscillation (the seed's Fig. 43: particles of the debris whose vertical stress
                    alternates in sign) = the mass-weighted RMS, over the moved particles,
                    of the deviation of sigma_yy from the mass-weighted mean of the moved
                    particles in the same grid cell, sqrt(sum m (s - s_c)^2 / sum m) [Pa],
                    and the share of the moved mass in vertical tension (sigma_yy > 0)

``-landslide_bodies`` restricts every measure to the particles of the named bodies (a
debris barrier's own settlement would otherwise count as run-out).

Summary ``landslide.{retrogression_m, runout_m, peak_velocity, peak_particle_speed,
time_at_rest_s, max_displacement_m, moved_mass, reference_time_s, stress_oscillation_pa,
stress_oscillation_max_pa, tension_share}`` (the oscillation as the RMS over the steps
with a moving mass, and its largest value; the tension share's mean over those steps);
``-landslide_history FILE`` writes one CSV row per step (time, the moving mass's speed, the
largest speed, the kinetic energy, retrogression, run-out, the largest displacement, the
stress oscillation, the tension share).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from mpi4py import MPI

from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.particles import REAL
from petscmpm.scene import Scene

OPTIONS = (
    Option("landslide_crest", "real", float("nan"), "landslide: x of the initial crest of "
           "the slope [m] (required)"),
    Option("landslide_toe", "real", float("nan"), "landslide: x of the initial toe of the "
           "slope [m] (required; the slope faces the toe)"),
    Option("landslide_moved", "real", 0.1, "landslide: displacement [m] above which a "
           "particle counts as moved (retrogression, run-out)", minimum=0.0, strict_min=True),
    Option("landslide_rest_speed", "real", 0.01, "landslide: speed [m/s] below which every "
           "particle must be for the slide to be at rest", minimum=0.0, strict_min=True),
    Option("landslide_history", "string", "", "landslide: CSV of time, moving-mass speed, "
           "largest speed, kinetic energy, retrogression, run-out, largest displacement per "
           "step"),
    Option("landslide_bodies", "string", "", "landslide: comma-separated scene bodies whose "
           "particles the measures count (empty: every body); leave out e.g. a barrier, "
           "whose own settlement would count as run-out"),
)


class Landslide(Scene):
    name = "landslide"
    dims = (2,)

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.add_prefix("landslide_")
        self.crest, self.toe, self.moved, self.rest_speed, self.history, measured = \
            self.read_options(reader, OPTIONS)
        names = [b.name for b in self.bodies]
        chosen = [n for n in measured.split(",") if n] if measured else names
        for n in chosen:
            if n not in names:
                raise UserError(f"option -landslide_bodies: value {measured!r} is not allowed; "
                                f"{n!r} is not a scene body (the bodies: {','.join(names)})")
        self.counted = np.array([n in chosen for n in names], dtype=np.int64)
        for name, v in (("landslide_crest", self.crest), ("landslide_toe", self.toe)):
            if not np.isfinite(v):
                raise UserError(f"option -{name}: value {v!r} is not allowed; give the x of "
                                "the slope's " + name.split("_")[1] + " [m] (required with "
                                "-mpm_case landslide)")
        if self.toe == self.crest:
            raise UserError(f"option -landslide_toe: value {self.toe:g} is not allowed; the "
                            "toe must lie on the other side of the slope than the crest "
                            f"(-landslide_crest {self.crest:g})")
        self.facing = 1.0 if self.toe > self.crest else -1.0
        self._cells = np.zeros((0, 2))  # per owned cell: moved mass, moved mass x sigma_yy
        self.track = {"ref_time": -1.0, "retrogression": 0.0, "runout": 0.0, "peak": 0.0,
                      "peak_particle": 0.0, "rest_time": -1.0, "max_disp": 0.0,
                      "moved_mass": 0.0, "osc_sq_sum": 0.0, "osc_max": 0.0,
                      "tension_sum": 0.0, "osc_steps": 0.0}

    def fields(self):
        return super().fields() + [("x_ref", self.dim, REAL)]

    # -------------------------------------------------------------- reference
    def _set_reference(self, sim, time):
        with sim.particles.access("x", "x_ref") as (x, xr):
            xr[:] = x
        t = self.track
        t.update(ref_time=time, retrogression=0.0, runout=0.0, peak=0.0, peak_particle=0.0,
                 rest_time=-1.0, max_disp=0.0, moved_mass=0.0, osc_sq_sum=0.0, osc_max=0.0,
                 tension_sum=0.0, osc_steps=0.0)

    def after_setup(self, sim):
        super().after_setup(sim)
        # a fresh run and every new stage measure from their start (an excavation at set-up
        # is the trigger); a restart keeps what its checkpoint had
        if not sim.restarted or sim.new_stage:
            self._set_reference(sim, sim.time)
        sim.check_paths({"landslide_history": self.history})
        if self.history and sim.starts_csv(self.history):
            with open(self.history, "w") as fh:
                fh.write("time,moving_speed,max_speed,kinetic,retrogression,runout,"
                         "max_displacement,stress_oscillation,tension_share\n")

    def before_step(self, sim, time):
        was_done = self.excavation.done
        super().before_step(sim, time)
        if self.excavation.done and not was_done:  # the trigger: measure from here
            self._set_reference(sim, time)

    # -------------------------------------------------------------- measures
    def after_step(self, sim, time):
        super().after_step(sim, time)
        g = sim.grid
        cs, ce = g.owned_cells()
        ncell = int(np.prod(ce - cs))
        if self._cells.shape[0] != ncell:
            self._cells = np.zeros((ncell, 2))
        with sim.particles.access("x", "x_ref", "v", "mass", "stress", "body") as \
                (x, xr, v, m, sig, body):
            loc = _measures(x, xr, v, m, body, self.counted, self.moved, self.crest, self.toe,
                            self.facing)
            osc = _stress_oscillation(x, xr, sig, m, body, self.counted, self.moved, g.lo,
                                      1.0 / g.h, cs, ce - cs, self._cells)
        mx, sm = np.empty(4), np.empty(6)
        sim.mpi.Allreduce(np.ascontiguousarray(loc[:4]), mx, op=MPI.MAX)  # elementwise
        sim.mpi.Allreduce(np.concatenate((loc[4:], osc)), sm, op=MPI.SUM)
        retro, runout, vmax, dmax = (float(a) for a in mx)
        moved_mass, moved_momentum, kinetic, dev_sq, _, tension = (float(a) for a in sm)
        speed = moved_momentum / moved_mass if moved_mass > 0 else 0.0
        oscillation = np.sqrt(dev_sq / moved_mass) if moved_mass > 0 else 0.0
        share = tension / moved_mass if moved_mass > 0 else 0.0
        t = self.track
        if moved_mass > 0:  # the oscillation's time means count the steps with a moving mass
            t["osc_sq_sum"] += oscillation ** 2
            t["osc_max"] = max(t["osc_max"], oscillation)
            t["tension_sum"] += share
            t["osc_steps"] += 1.0
        t["retrogression"] = max(t["retrogression"], retro)
        t["runout"] = max(t["runout"], runout)
        t["max_disp"], t["moved_mass"] = max(t["max_disp"], dmax), moved_mass
        t["peak_particle"] = max(t["peak_particle"], vmax)
        if speed > t["peak"]:
            t["peak"], t["rest_time"] = speed, -1.0
        elif t["rest_time"] < 0 and t["peak"] > 0 and vmax < self.rest_speed:
            t["rest_time"] = time - t["ref_time"]
        if self.history and sim.mpi.rank == 0:
            with open(self.history, "a") as fh:
                fh.write(",".join(repr(float(a)) for a in (
                    time, speed, vmax, kinetic * sim.geometry.total_factor, t["retrogression"],
                    t["runout"], t["max_disp"], oscillation, share)) + "\n")

    def summary(self, sim):
        out = super().summary(sim)
        t = self.track
        out["landslide"] = {
            "retrogression_m": t["retrogression"], "runout_m": t["runout"],
            "peak_velocity": t["peak"], "peak_particle_speed": t["peak_particle"],
            "time_at_rest_s": t["rest_time"] if t["rest_time"] >= 0 else None,
            "max_displacement_m": t["max_disp"], "moved_mass": t["moved_mass"],
            "reference_time_s": t["ref_time"], "crest": self.crest, "toe": self.toe,
            "moved_threshold_m": self.moved, "rest_speed": self.rest_speed,
            "stress_oscillation_pa": np.sqrt(t["osc_sq_sum"] / max(t["osc_steps"], 1.0)),
            "stress_oscillation_max_pa": t["osc_max"],
            "tension_share": t["tension_sum"] / max(t["osc_steps"], 1.0)}
        return out

    def state(self):
        out = super().state()
        out.update({f"landslide_{k}": float(v) for k, v in self.track.items()})
        return out

    def restore_state(self, state):
        super().restore_state(state)
        for k in self.track:
            if f"landslide_{k}" in state:
                self.track[k] = float(state[f"landslide_{k}"])


@nb.njit(cache=True)
def _measures(x, xr, v, m, body, counted, moved, crest, toe, s):
    """This rank's [retrogression, run-out, max speed, max displacement, moved mass,
    moved mass x speed, kinetic energy] (the module doc's definitions) over the particles
    of the counted bodies."""
    out = np.zeros(7)
    for p in range(x.shape[0]):
        if counted[body[p, 0]] == 0:
            continue
        dx, dy = x[p, 0] - xr[p, 0], x[p, 1] - xr[p, 1]
        d = np.sqrt(dx * dx + dy * dy)
        sp = np.sqrt(v[p, 0] * v[p, 0] + v[p, 1] * v[p, 1])
        out[2] = max(out[2], sp)
        out[3] = max(out[3], d)
        out[6] += 0.5 * m[p, 0] * sp * sp
        if d > moved:
            out[0] = max(out[0], s * (crest - xr[p, 0]))
            out[1] = max(out[1], s * (x[p, 0] - toe))
            out[4] += m[p, 0]
            out[5] += m[p, 0] * sp
    return out


@nb.njit(cache=True)
def _stress_oscillation(x, xr, stress, m, body, counted, moved, lo, inv_h, cstart, cshape,
                        cells):
    """This rank's [sum m (s_yy - s_c)^2, 0, moved mass in vertical tension] over the moved
    particles of the counted bodies, s_c the mass-weighted mean sigma_yy of those particles
    in the same owned cell (the migration keeps every particle in its rank's cells; the index is
    clamped on the upper faces)."""
    cells[:] = 0.0
    n = x.shape[0]
    out = np.zeros(3)
    cell = np.empty(n, dtype=np.int64)
    for p in range(n):
        dx, dy = x[p, 0] - xr[p, 0], x[p, 1] - xr[p, 1]
        if dx * dx + dy * dy <= moved * moved or counted[body[p, 0]] == 0:
            cell[p] = -1
            continue
        k = 0
        stride = 1
        for d in range(2):
            c = int(np.floor((x[p, d] - lo[d]) * inv_h)) - cstart[d]
            k += min(max(c, 0), cshape[d] - 1) * stride
            stride *= cshape[d]
        cell[p] = k
        cells[k, 0] += m[p, 0]
        cells[k, 1] += m[p, 0] * stress[p, 3]
        if stress[p, 3] > 0.0:
            out[2] += m[p, 0]
    for p in range(n):
        k = cell[p]
        if k >= 0:
            dev = stress[p, 3] - cells[k, 1] / cells[k, 0]
            out[0] += m[p, 0] * dev * dev
    return out
