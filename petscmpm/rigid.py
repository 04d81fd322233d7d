"""Rigid bodies of a scene and their friction contact with the material.

    -body_NAME_rigid true                   the body is rigid: its geometry is its shape
    -body_NAME_geometry box:|polygon:|disk: (no particles are seeded for it)
    -body_NAME_motion prescribed|free
    -body_NAME_motion_velocity vx,vy        prescribed: constant velocity [m/s], or
                                            csv:FILE with columns t,vx,vy (linear in t)
    -body_NAME_velocity vx,vy               free: initial velocity
    -body_NAME_mass M | -body_NAME_density  free: total mass [kg] (or density x volume;
                                            axisymmetric: the volume of revolution)
    -body_NAME_history FILE                 CSV: step, time, position, velocity,
                                            acceleration, contact force
    -contact_friction MU, -contact_NAME1_NAME2_friction MU (per pair, NAME1 or NAME2 the
                                            rigid body)

Contact (Bardenhagen et al. 2000, 2001, with the rigid body's own geometry giving the
normal): the body is its region translated by ``offset``.  After the grid update, at every
node with material mass that lies inside the body (signed distance phi <= 0, n the outward
normal at the nearest boundary point), the velocity relative to the body v_rel = v - V is
corrected as on a frictional wall (petscmpm/walls.py): approaching (v_rel . n < 0) loses its
normal part, its tangential part is reduced by min(mu dv_n, |v_rel,t|) (stick or Coulomb
slip), separating is free.  The material's momentum change sum_i m_i dv_i is the impulse
the body gave it; the body takes the opposite, F = -sum_i m_i dv_i / dt (over the ranks;
2 pi times it in an axisymmetric run).  A free body then moves by symplectic Euler,
V += dt (g + F / M), offset += dt V (on the axis of an axisymmetric run: along z only);
a prescribed one by offset += dt V(t + dt/2).  Contact begins when the material's nodes
reach inside the body (within about one cell of its surface for the material points).
Frictional dissipation: sum m |dv_t| |v_rel,t'| (friction impulse times slip).
"""

from __future__ import annotations

import math
import os

import numba as nb
import numpy as np

from petscmpm import geometry
from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.walls import CONTACT_FRICTION

MOTIONS = ("prescribed", "free")
CONTACT_GAP = Option("contact_gap", "real", 0.0, "rigid contact: nodes within this distance "
                     "outside a rigid body's surface, in cell sizes h, count as in contact "
                     "(0: only nodes inside it)", minimum=0.0)


def rigid_options(prefix):
    return (
        Option(prefix + "motion", "choice", "prescribed", "rigid body: prescribed velocity "
               "or free (mass, gravity and the contact force)", choices=MOTIONS),
        Option(prefix + "motion_velocity", "string", "0,0", "rigid body: prescribed velocity "
               "vx,vy [m/s] or csv:FILE (columns t,vx,vy, linear in t)"),
        Option(prefix + "mass", "real", 0.0, "rigid body: total mass of a free body [kg] "
               "(0: -body_NAME_density times its volume)", minimum=0.0),
        Option(prefix + "density", "real", 0.0, "rigid body: density of a free body "
               "[kg/m^3] (its mass when -body_NAME_mass is not given)", minimum=0.0),
        Option(prefix + "history", "string", "", "rigid body: CSV of time, position, "
               "velocity, acceleration and contact force per step"),
    )


def _polygon_of(region, option, spec):
    """The region as a counter-clockwise polygon (a disk by 256 chords)."""
    if isinstance(region, geometry.Polygon):
        P = region.P
    elif isinstance(region, geometry.Box):
        (x0, y0), (x1, y1) = region.lo, region.hi
        P = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    elif isinstance(region, geometry.Annulus) and region.r0 == 0:
        a = np.linspace(0.0, 2 * np.pi, 256, endpoint=False)
        P = region.c + region.r1 * np.stack([np.cos(a), np.sin(a)], axis=1)
    else:
        raise UserError(f"option -{option}: value {spec!r} is not allowed for a rigid body; "
                        "use box:, polygon: or disk:")
    return _counter_clockwise(P)


def _counter_clockwise(P):
    """The vertices as a contiguous counter-clockwise array (shoelace sign)."""
    P = np.ascontiguousarray(P, dtype=float)
    x, y = P[:, 0], P[:, 1]
    return P if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0 else P[::-1].copy()


def _polygon_moments(P):
    """(area, centroid) of a simple polygon (shoelace)."""
    x, y = P[:, 0], P[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    A = 0.5 * c.sum()
    return abs(A), np.array([((x + xn) * c).sum(), ((y + yn) * c).sum()]) / (6.0 * A)


class VelocityTable:
    """A prescribed velocity: constant, or linear in t between the rows of a CSV table
    (constant beyond its ends)."""

    def __init__(self, text, option, base_dir=""):
        if text.startswith("csv:"):
            path = text[4:]
            if not os.path.isabs(path):
                path = os.path.join(base_dir, path)
            try:
                tab = np.loadtxt(path, delimiter=",", ndmin=2, comments="#")
            except (OSError, ValueError) as e:
                raise UserError(f"option -{option}: value {text!r} is not allowed; "
                                f"{getattr(e, 'strerror', None) or e}") from None
            if tab.shape[1] != 3 or tab.shape[0] < 1 or np.any(np.diff(tab[:, 0]) <= 0) \
                    or not np.all(np.isfinite(tab)):
                raise UserError(f"option -{option}: value {text!r} is not allowed; the table "
                                "needs columns t,vx,vy with increasing t")
            self.t, self.v = tab[:, 0], tab[:, 1:]
        else:
            try:
                v = [float(s) for s in text.split(",")]
            except ValueError:
                v = []
            if len(v) != 2 or not np.all(np.isfinite(v)):
                raise UserError(f"option -{option}: value {text!r} is not allowed; give vx,vy "
                                "[m/s] or csv:FILE")
            self.t, self.v = np.zeros(1), np.array([v])
        self.text = text

    def __call__(self, t):
        if self.t.size == 1:
            return self.v[0].copy()
        return np.array([np.interp(t, self.t, self.v[:, k]) for k in range(2)])


class RigidBody:
    """One rigid body: its polygon, its motion, its state (offset, velocity, force)."""

    def __init__(self, reader, name, dim, base_dir, friction):
        pre = f"body_{name}_"
        reader.declare(*rigid_options(pre))
        if dim != 2:
            raise UserError(f"option -{pre}rigid: rigid bodies need -mpm_dim 2")
        spec = reader.get(pre + "geometry") if reader.is_set(pre + "geometry") else ""
        if not spec:
            raise UserError(f"option -{pre}geometry: missing; rigid body {name} needs a "
                            "region (box:, polygon: or disk:)")
        self.name, self.prefix = name, pre
        self.spec = spec
        self.P = _polygon_of(geometry.parse(spec, dim, pre + "geometry", base_dir),
                             pre + "geometry", spec)
        self.area, self.centroid = _polygon_moments(self.P)
        self.motion = reader.get(pre + "motion")
        self.mu = friction
        self.offset = np.zeros(2)
        self.velocity = np.zeros(2)
        self.force = np.zeros(2)
        self.acceleration = np.zeros(2)
        self.friction_work = 0.0  # [J, total]
        self.history_file = reader.get(pre + "history")
        self.history_option = pre + "history"
        self.table = None
        self.mass = 0.0
        if self.motion == "prescribed":
            self.table = VelocityTable(reader.get(pre + "motion_velocity"),
                                       pre + "motion_velocity", base_dir)
            self.velocity = self.table(0.0)
        else:
            v0 = reader.get(pre + "velocity")
            if v0:
                if len(v0) != 2:
                    raise UserError(f"option -{pre}velocity: value "
                                    f"{','.join(map(str, v0))!r} is not allowed; give 2 "
                                    "components")
                self.velocity = np.array(v0, float)
            self.mass_option = reader.get(pre + "mass")
            self.density = reader.get(pre + "density") if self.mass_option == 0 else 0.0
            if self.mass_option == 0 and self.density == 0:
                raise UserError(f"option -{pre}mass: value 0 is not allowed for the free rigid "
                                f"body {name}; give -{pre}mass M > 0 or -{pre}density")

    def setup(self, sim):
        """The mass of a free body from its density and the run's geometry; the history."""
        self.open_history(sim)
        if self.motion == "free":
            if self.mass_option > 0:
                self.mass = self.mass_option
            else:  # plane: per unit thickness; axisymmetric: 2 pi rbar A (Pappus)
                vol = self.area * (sim.geometry.total_factor * self.centroid[0]
                                   if sim.geometry.hoop else 1.0)
                self.mass = self.density * vol
            if sim.geometry.hoop:
                self.velocity[0] = 0.0  # on the axis of revolution: along z only

    @classmethod
    def make(cls, name, vertices, mu, motion="prescribed", mass=0.0, velocity=(0.0, 0.0),
             history="", history_option=""):
        """A rigid body a case builds itself (no -body_ options): the polygon ``vertices``;
        prescribed bodies keep ``velocity``, free ones start with it."""
        b = cls.__new__(cls)
        b.name, b.prefix, b.mu = name, f"body_{name}_", mu
        b.P = _counter_clockwise(vertices)
        b.spec = "polygon:" + ",".join(f"{c:g}" for c in b.P.reshape(-1))
        b.area, b.centroid = _polygon_moments(b.P)
        b.motion, b.mass = motion, float(mass)
        b.mass_option, b.density = float(mass), 0.0
        b.table = VelocityTable(f"{velocity[0]!r},{velocity[1]!r}", "") \
            if motion == "prescribed" else None
        b.offset, b.velocity = np.zeros(2), np.array(velocity, float)
        b.force, b.acceleration = np.zeros(2), np.zeros(2)
        b.friction_work, b.history_file = 0.0, history
        b.history_option = history_option or b.prefix + "history"
        return b

    @classmethod
    def at_rest(cls, name, vertices, mu):
        """A fixed rigid body of a case."""
        return cls.make(name, vertices, mu)

    # ------------------------------------------------------------- history
    def open_history(self, sim):
        """Start the CSV (a continued run appends)."""
        if not self.history_file:
            return
        sim.check_paths({self.history_option: self.history_file})
        if sim.starts_csv(self.history_file):
            with open(self.history_file, "w") as fh:
                fh.write("time,x,y,vx,vy,ax,ay,fx,fy\n")
                fh.write(self._row(0.0))

    def _row(self, time):
        vals = [time, *self.position(), *self.velocity, *self.acceleration, *self.force]
        return ",".join(repr(float(v)) for v in vals) + "\n"

    def record(self, sim, time):
        if self.history_file and sim.mpi.rank == 0:
            with open(self.history_file, "a") as fh:
                fh.write(self._row(time))

    # ------------------------------------------------------------- state
    def position(self):
        return self.centroid + self.offset

    def state(self):
        k = f"rigid_{self.name}_"
        return {k + "ox": self.offset[0], k + "oy": self.offset[1], k + "vx": self.velocity[0],
                k + "vy": self.velocity[1], k + "fx": self.force[0], k + "fy": self.force[1],
                k + "friction_work": self.friction_work}

    def restore_state(self, state):
        k = f"rigid_{self.name}_"
        if k + "ox" in state:
            self.offset = np.array([state[k + "ox"], state[k + "oy"]], float)
            self.velocity = np.array([state[k + "vx"], state[k + "vy"]], float)
            self.force = np.array([state[k + "fx"], state[k + "fy"]], float)
            self.friction_work = float(state.get(k + "friction_work", 0.0))

    def summary(self):
        return {"position": self.position().tolist(), "displacement": self.offset.tolist(),
                "velocity": self.velocity.tolist(), "acceleration": self.acceleration.tolist(),
                "force": self.force.tolist(), "motion": self.motion, "mass": self.mass,
                "friction": self.mu, "friction_work": self.friction_work,
                "geometry": self.spec}


class RigidContact:
    """Every rigid body of a run as one coupling of the explicit steppers."""

    def __init__(self, bodies, gap=0.0):
        self.bodies = list(bodies)
        self.gap = gap  # [m]
        self.xy = None
        self._impulse = np.zeros((len(self.bodies), 3))  # this rank's [px, py, friction]
        self._friction = 0.0  # this rank's frictional dissipation (per radian if axisym.)
        self._work = 0.0      # total work of gravity on free bodies and of prescribed ones

    def setup(self, sim):
        # a node's coordinates for each of its rows (one per body's field, multifield)
        self.xy = np.ascontiguousarray(sim.field_layout.rows(
            sim.grid.owned_node_coordinates().reshape(-1, 2)))
        self.axis = bool(sim.geometry.hoop)
        for b in self.bodies:
            b.setup(sim)

    def apply(self, g, out, dim, mtol, a_scale, u_col, u_scale, mask):
        self._impulse[:] = 0.0
        for k, b in enumerate(self.bodies):
            rigid_contact(self.xy, b.P, b.offset, b.velocity, b.mu, self.gap, self.axis, g,
                          mtol, out, dim, a_scale, u_col, u_scale, mask, self._impulse[k])
        self._friction += float(self._impulse[:, 2].sum())

    def finish(self, sim, dt, time):
        """Forces on the bodies (collective) and their motion over the step."""
        imp = sim.mpi.allreduce(self._impulse) * sim.geometry.total_factor
        gravity = np.asarray(sim.assembly.gravity, float)
        for k, b in enumerate(self.bodies):
            b.force = -imp[k, :2] / dt
            b.friction_work += imp[k, 2]
            v_old, x_old = b.velocity.copy(), b.offset.copy()
            if b.motion == "free":
                b.velocity = b.velocity + dt * (gravity + b.force / b.mass)
                if sim.geometry.hoop:
                    b.velocity[0] = 0.0
                b.offset = b.offset + dt * b.velocity
                self._work += b.mass * float(gravity @ (b.offset - x_old))
            else:
                b.offset = b.offset + dt * b.table(time + 0.5 * dt)
                b.velocity = b.table(time + dt)
                self._work -= float(b.force @ (b.offset - x_old))  # done on the material
            b.acceleration = (b.velocity - v_old) / dt
            b.record(sim, time + dt)

    # ----------------------------------------------------------- balances
    def friction_dissipation(self):
        return self._friction

    def kinetic_energy(self):
        return float(sum(0.5 * b.mass * b.velocity @ b.velocity for b in self.bodies
                         if b.motion == "free"))

    def work(self):
        return self._work

    def momentum(self):
        """Total momentum of the free bodies."""
        return sum((b.mass * b.velocity for b in self.bodies if b.motion == "free"),
                   np.zeros(2))

    def state(self):
        out = {"rigid_work": self._work, "rigid_friction": self._friction}
        for b in self.bodies:
            out.update(b.state())
        return out

    def restore_state(self, states, rank, same_layout):
        from petscmpm.io.checkpoint import rank_share

        self._work = float(states[0].get("rigid_work", 0.0))
        self._friction = rank_share(states, "rigid_friction", rank, same_layout)
        for b in self.bodies:
            b.restore_state(states[0])


def read_rigid_bodies(reader, dim, names, base_dir, deformable):
    """The rigid bodies among ``names`` with their friction coefficients."""
    reader.declare(CONTACT_FRICTION)
    out = []
    for n in names:
        mu = reader.get("contact_friction")
        for other in deformable:
            for key in (f"contact_{n}_{other}_friction", f"contact_{other}_{n}_friction"):
                reader.declare(Option(key, "real", mu, f"friction coefficient between {n} "
                                      f"and {other}", minimum=0.0))
                if reader.is_set(key):
                    mu = reader.get(key)
        out.append(RigidBody(reader, n, dim, base_dir, mu))
    return out


@nb.njit(cache=True)
def polygon_distance(P, x, y, axis):
    """(signed distance, outward normal nx, ny) of the point (x, y) to the closed
    counter-clockwise polygon P: negative inside (even-odd rule), the normal pointing out
    of the polygon at the nearest boundary point.  ``axis`` (axisymmetric runs): edges on
    r = 0 are not surface (the body continues by symmetry), and points on the axis are
    tested just off it."""
    nv = P.shape[0]
    best = np.inf
    nx = ny = 0.0
    inside = False
    xt = max(x, 1e-12 * (abs(y) + 1.0)) if axis else x
    for k in range(nv):
        ax, ay = P[k, 0], P[k, 1]
        bx, by = P[(k + 1) % nv, 0], P[(k + 1) % nv, 1]
        if (ay > y) != (by > y):
            if xt < ax + (y - ay) * (bx - ax) / (by - ay):
                inside = not inside
        if axis and ax == 0.0 and bx == 0.0:
            continue
        ex, ey = bx - ax, by - ay
        L2 = ex * ex + ey * ey
        t = min(max(((x - ax) * ex + (y - ay) * ey) / L2, 0.0), 1.0)
        qx, qy = ax + t * ex, ay + t * ey
        d = math.hypot(x - qx, y - qy)
        if d < best:
            best = d
            if d > 1e-14 * math.sqrt(L2):
                nx, ny = (x - qx) / d, (y - qy) / d
            else:  # on the edge: its outward normal (counter-clockwise polygon)
                ln = math.sqrt(L2)
                nx, ny = ey / ln, -ex / ln
                inside = False
    if inside:
        return -best, -nx, -ny
    return best, nx, ny


@nb.njit(cache=True)
def rigid_contact(xy, P, off, V, mu, gap, axis, g, mtol, out, dim, a_scale, u_col, u_scale,
                  mask, acc):
    """The module doc's correction at the owned nodes ``xy`` inside the polygon P + off
    moving at V; acc[:] += [sum m dv_x, sum m dv_y, frictional dissipation].  Components
    the boundary conditions constrain (``mask`` 0: the axis, a fixed face) keep their
    values (the reaction there is the constraint's, not the body's)."""
    # the body's bounding box, widened by the gap: nodes outside it cannot be in contact
    x0, x1 = P[:, 0].min() + off[0] - gap, P[:, 0].max() + off[0] + gap
    y0, y1 = P[:, 1].min() + off[1] - gap, P[:, 1].max() + off[1] + gap
    for i in range(xy.shape[0]):
        m = g[i, 0]
        if m <= mtol or xy[i, 0] < x0 or xy[i, 0] > x1 or xy[i, 1] < y0 or xy[i, 1] > y1:
            continue
        phi, nx, ny = polygon_distance(P, xy[i, 0] - off[0], xy[i, 1] - off[1], axis)
        if phi > gap:
            continue
        rx, ry = out[i, 0] - V[0], out[i, 1] - V[1]
        vn = rx * nx + ry * ny
        if vn >= 0.0:
            continue  # separating: no adhesion
        dvn = -vn
        dvt = 0.0
        slip = 0.0
        f = 1.0
        if mask[i, 0] > 0.0 and mask[i, 1] > 0.0:
            tx, ty = rx - vn * nx, ry - vn * ny
            slip = math.hypot(tx, ty)
            dvt = min(mu * dvn, slip)
            f = 1.0 - dvt / slip if slip > 0.0 else 1.0
            dvx, dvy = tx * f - rx, ty * f - ry
        else:  # one free component (the axis, a roller): it alone removes the approach
            mx, my = nx * mask[i, 0], ny * mask[i, 1]
            den = mx * nx + my * ny
            if den < 1e-12:
                continue
            dvx, dvy = dvn * mx / den, dvn * my / den
        out[i, 0] += dvx
        out[i, 1] += dvy
        out[i, dim] += dvx * a_scale
        out[i, dim + 1] += dvy * a_scale
        if u_col >= 0:
            out[i, u_col] += dvx * u_scale
            out[i, u_col + 1] += dvy * u_scale
        acc[0] += m * dvx
        acc[1] += m * dvy
        acc[2] += m * dvt * slip * f  # friction impulse times the slip after it
