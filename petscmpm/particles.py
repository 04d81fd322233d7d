"""Material points in a DMSwarm: fields registered on demand, seeding and migration.

The swarm is of BASIC type: after each step the owner rank of every particle is computed
from the DMDA's ownership ranges and the particle's cell, written into ``DMSwarm_rank``,
and ``migrate(remove_sent_points=True)`` ships the particle there, however far it went
(PIC-type migration only reaches neighbour ranks and drops the rest; see
docs/theory.md, "Migration").
"""

from __future__ import annotations

import contextlib

import numba as nb
import numpy as np
from petsc4py import PETSc

from petscmpm.errors import UserError

REAL = PETSc.ScalarType
INT = PETSc.IntType
OUTSIDE_POLICIES = ("stop", "delete")


def core_fields(dim):
    """Fields every simulation carries: position, velocity, mass, reference volume,
    deformation gradient, Cauchy stress and a rank-independent particle id."""
    return [("x", dim, REAL), ("v", dim, REAL), ("mass", 1, REAL), ("vol0", 1, REAL),
            ("F", dim * dim, REAL), ("stress", dim * dim, REAL), ("id", 1, INT)]


class Particles:
    """A DMSwarm holding the material points, with the fields that the scene asked for."""

    def __init__(self, comm, dim, fields):
        self.comm = comm
        self.dim = dim
        self.swarm = PETSc.DMSwarm().create(comm=comm)
        self.swarm.setDimension(dim)
        self.swarm.setType(PETSc.DMSwarm.Type.BASIC)
        self.swarm.initializeFieldRegister()
        self.fields = {}
        for name, bs, dtype in fields:
            if name in self.fields:
                if self.fields[name] != (bs, dtype):
                    raise ValueError(f"field {name} registered twice with different layouts")
                continue
            self.swarm.registerField(name, bs, dtype=dtype)
            self.fields[name] = (bs, dtype)
        self.swarm.finalizeFieldRegister()
        self.swarm.setLocalSizes(0, 16)
        self.deleted = 0  # particles removed by the 'delete' outside-grid policy, all ranks
        self._owner = None  # scratch: owner rank per particle (classify)
        self._nmove = None  # particles to send, valid from handle_outside until migrate
        self._moves = None  # classify's owner array (None: all this rank's) for migrate
        self._home = -1  # local size when a G2P found every new position at home (home_box)
        # scenes of several bodies keep each rank's particles grouped by the integer field
        # 'body' (materials then work on contiguous ranges): see group_by_body
        self.nbodies = 0
        self.body_start = np.zeros(1, dtype=np.int64)
        # the positions that decide a particle's cell and owner: "x", or "X0" when the
        # implicit stepper works in the total-Lagrangian frame (shapes at X0)
        self.position_field = "x"

    # --------------------------------------------------------------- access
    @property
    def local_size(self) -> int:
        return self.swarm.getLocalSize()

    @property
    def global_size(self) -> int:
        return self.swarm.getSize()

    def field_bytes(self):
        """Bytes a particle's registered fields take ({name: bytes}; DMSwarm adds its own
        rank and cell-id integers)."""
        return {name: bs * np.dtype(dtype).itemsize for name, (bs, dtype) in
                self.fields.items()}

    def has(self, name) -> bool:
        return name in self.fields

    @contextlib.contextmanager
    def access(self, *names):
        """Zero-copy (n, bs) views of the named fields, valid inside the ``with`` only."""
        views = []
        got = []
        try:
            for name in names:
                bs, _ = self.fields[name]
                arr = self.swarm.getField(name)
                got.append(name)
                views.append(arr.reshape(-1, bs))
            yield views if len(views) > 1 else views[0]
        finally:
            for name in got:
                self.swarm.restoreField(name)

    def flagged_id(self, local_index):
        """Collective: the smallest particle id among the ranks' flagged local particles
        (``local_index`` >= 0 on a rank that found one, -1 elsewhere), or -1 if none."""
        with self.access("id") as ids:
            mine = int(ids[local_index, 0]) if local_index >= 0 else -1
        found = [i for i in self.comm.tompi4py().allgather(mine) if i >= 0]
        return min(found) if found else -1

    def body_range(self, b):
        """(start, stop) of body ``b``'s particles on this rank (grouped by body)."""
        return int(self.body_start[b]), int(self.body_start[b + 1])

    def group_by_body(self, nbodies=None):
        """Reorder this rank's particles so that each body's are contiguous and in body
        order (a stable counting sort of every field, done only when the order is broken:
        after seeding, migration or removals).  Sets ``body_start``."""
        if nbodies is not None:
            self.nbodies = int(nbodies)
        if self.nbodies == 0:
            return
        with self.access("body") as body:
            start, grouped = _body_starts(body[:, 0], self.nbodies)
            perm = None if grouped else _counting_sort(body[:, 0], start)
        self.body_start = start
        if perm is None:
            return
        for name in self.fields:
            with self.access(name) as a:
                a[:] = a[perm]

    def fill(self, X, vol, mass, ids, body=None):
        """Replace this rank's particles by the given ones (undeformed, at rest)."""
        n = X.shape[0]
        self.swarm.setLocalSizes(n, max(16, n // 10))
        with self.access("x", "v", "mass", "vol0", "F", "stress", "id") as (x, v, m, v0, F, s, i):
            x[:] = X
            v[:] = 0.0
            v0[:, 0] = vol
            m[:, 0] = mass
            F[:] = np.eye(self.dim).reshape(-1)
            s[:] = 0.0
            i[:, 0] = ids
        if self.has("X0"):
            with self.access("X0") as x0:
                x0[:] = X
        if body is not None:
            with self.access("body") as b:
                b[:, 0] = body
        return self.comm.tompi4py().allreduce(n)

    # -------------------------------------------------------------- seeding
    def seed(self, grid, ppc, density, inside=None):
        """k^dim particles per cell at the Gauss-like regular positions (i + 1/2)/k.

        Only the cells this rank owns are seeded, so no migration is needed; ``inside(X)``
        (vectorised, (n, dim) -> bool) keeps particles of a region.  Ids are
        ``cell_global_index * k^dim + sub_index``: the same on any number of ranks.
        """
        dim, k, h = self.dim, ppc, grid.h
        X, ids = lattice_points(grid, k)
        if inside is not None:
            keep = np.asarray(inside(X), dtype=bool)
            X, ids = X[keep], ids[keep]
        n = X.shape[0]
        vol = (h / k) ** dim
        total = self.fill(X, np.full(n, vol), np.full(n, density * vol), ids)
        if total == 0:
            raise UserError("seeding produced no particles: the case region does not meet the grid")
        return total

    def seed_points(self, grid, X, vol, density, domains=None):
        """Seed given points (all ranks pass the same list): each rank keeps those in its
        cells.  Ids are the points' list indices, so they do not depend on the ranks.
        Returns the global count and this rank's rows of ``domains`` (or None)."""
        X = np.asarray(X, dtype=float).reshape(-1, self.dim)
        owner = grid.owner_rank_of_cells(grid.cell_of(X))
        if not np.all(grid.inside(X)):
            raise UserError("the case seeds particles outside the grid")
        mine = np.flatnonzero(owner == self.comm.getRank())
        total = self.fill(X[mine], vol[mine], density * vol[mine], mine)
        return total, (None if domains is None else domains[mine])

    # ------------------------------------------------------------ migration
    def home_box(self, grid):
        """(lo_0 .., hi_0 ..) of this rank's owned cells shrunk by 1e-9 h (far more than the
        rounding of (x - lo) / h): a particle strictly inside is this rank's, inside the
        grid (``_classify``; the fused G2P kernels count the new positions outside it)."""
        start, end = grid.owned_cells()
        margin = 1e-9 * grid.h
        return (grid.lo + start * grid.h + margin, grid.lo + end * grid.h - margin)

    def positions_at_home(self, away):
        """A G2P that moved the particles found ``away`` new positions outside
        ``home_box``: with none, the next classification (the step's migration) is known
        without its pass over the positions.  Any other change of x must not follow."""
        self._home = self.local_size if away == 0 else -1

    def forget_classification(self):
        """The particles changed (removed, read back): classify them again."""
        self._nmove = self._moves = None
        self._home = -1

    def classify(self, grid):
        """Owner rank of every local particle (-1 outside the grid), the number outside
        and the number that must move to another rank (one numba pass; none after a G2P
        that found every particle at home: ``positions_at_home``).  The owner array is
        None when every particle is this rank's."""
        n = self.local_size
        if self._home == n:
            self._home = -1
            return None, 0, 0
        self._home = -1
        if self._owner is None or self._owner.shape[0] < n:
            self._owner = np.empty(int(n * 1.25) + 16, dtype=np.int64)
        owner = self._owner[:n]
        with self.access(self.position_field) as x:
            if self.comm.getSize() == 1:  # one owner: only the box test
                nout = _classify_serial(x, grid.lo, grid.hi, owner)
                return (owner if nout else None), nout, 0
            olo, ohi = self.home_box(grid)
            nout, nmove = _classify(x, grid.lo, grid.hi, grid.h,
                                    np.asarray(grid.ncells, dtype=np.int64),
                                    grid.cell_rank_offset, self.comm.getRank(), olo, ohi,
                                    owner)
        return owner, nout, nmove

    def handle_outside(self, grid, policy, step, time):
        """Apply the outside-grid policy: 'stop' raises naming the first particle (by id),
        'delete' removes the particles and counts them.  Collective."""
        mpi = self.comm.tompi4py()
        owner, nout_local, self._nmove = self.classify(grid)
        self._moves = owner
        nout = mpi.allreduce(nout_local) if mpi.size > 1 else nout_local
        if nout == 0:
            return 0
        with self.access("x", "id") as (x, ids):
            out = np.flatnonzero(owner < 0) if owner is not None else np.zeros(0, np.int64)
            first = int(ids[out, 0].min()) if out.size else np.iinfo(np.int64).max
            pos = x[out[np.argmin(ids[out, 0])]].tolist() if out.size else None
        if policy == "stop":
            gid, where = min(mpi.allgather((first, pos)), key=lambda c: c[0])
            raise UserError(f"particle id {gid} left the grid at step {step}, t = {time:.6g} s, "
                            f"x = {[round(c, 6) for c in where]} (grid {grid.lo.tolist()}.."
                            f"{grid.hi.tolist()}); use -mpm_outside delete to remove such "
                            "particles")
        self.remove(out)
        self.deleted += nout
        return nout

    def remove(self, rows):
        """Remove this rank's particles at the local indices ``rows`` (not collective)."""
        for p in np.sort(np.asarray(rows, dtype=np.int64))[::-1]:
            self.swarm.removePointAtIndex(int(p))
        self.forget_classification()
        if len(rows):
            self.group_by_body()

    def migrate(self, grid):
        """Send every particle to the rank owning its cell (any distance). Collective.

        Uses the classification of ``handle_outside`` when nothing changed since."""
        if self.comm.getSize() == 1:
            return 0
        if self._nmove is None:
            owner, nout, moving = self.classify(grid)
            if nout:
                raise ValueError("migrate() called with particles outside the grid")
        else:
            owner, moving = self._moves, self._nmove
        self._nmove = self._moves = None
        if self.comm.tompi4py().allreduce(moving) == 0:
            return 0
        rank = self.swarm.getField("DMSwarm_rank")
        try:
            rank.reshape(-1)[:] = self.comm.getRank() if owner is None else owner
        finally:
            self.swarm.restoreField("DMSwarm_rank")
        self.swarm.migrate(remove_sent_points=True)
        self.group_by_body()
        return moving


def lattice_points(grid, k, block=0):
    """This rank's lattice points, k^dim per owned cell at (i + 1/2)/k, and their ids
    ``block + cell_global_index * k^dim + sub_index`` (the same on any number of ranks)."""
    dim, h = grid.dim, grid.h
    start, end = grid.owned_cells()
    axes = [np.arange(start[d], end[d]) for d in range(dim)]
    cells = np.stack(np.meshgrid(*axes[::-1], indexing="ij")[::-1], -1).reshape(-1, dim)
    sub = np.stack(np.meshgrid(*[np.arange(k)] * dim, indexing="ij")[::-1], -1).reshape(-1, dim)
    X = (grid.lo + h * (cells[:, None, :] + (sub[None, :, :] + 0.5) / k)).reshape(-1, dim)
    cstride = np.cumprod([1, *grid.ncells[:-1]]).astype(np.int64)  # x fastest
    cell_flat = cells.astype(np.int64) @ cstride
    sub_flat = sub.astype(np.int64) @ (k ** np.arange(dim, dtype=np.int64))
    ids = (block + cell_flat[:, None] * k**dim + sub_flat[None, :]).reshape(-1)
    return X, ids


@nb.njit(cache=True)
def _classify(x, lo, hi, h, ncells, cell_rank_offset, me, olo, ohi, owner):
    """Owner rank per particle from its cell; -1 for particles outside the closed box.
    A particle strictly inside ``olo``..``ohi`` (this rank's owned cells shrunk by 1e-9
    h, far more than the rounding of (x - lo) / h) is this rank's without the divisions."""
    n, dim = x.shape
    nout = 0
    nmove = 0
    for p in range(n):
        home = True
        for d in range(dim):
            if not (olo[d] < x[p, d] < ohi[d]):
                home = False
        if home:
            owner[p] = me
            continue
        r = 0
        outside = False
        for d in range(dim):
            xd = x[p, d]
            if not (lo[d] <= xd <= hi[d]):  # also catches NaN
                outside = True
                break
            c = int((xd - lo[d]) / h)
            if c > ncells[d] - 1:
                c = ncells[d] - 1
            r += cell_rank_offset[d, c]
        if outside:
            owner[p] = -1
            nout += 1
        else:
            owner[p] = r
            if r != me:
                nmove += 1
    return nout, nmove


@nb.njit(cache=True)
def _classify_serial(x, lo, hi, owner):
    """``_classify`` on one rank: the number outside the closed box (also NaN), and only
    when there are any, owner 0 inside and -1 outside (one rank reads the owners only
    then: the usual step writes no owner array)."""
    n, dim = x.shape
    nout = 0
    for p in range(n):
        for d in range(dim):
            if not (lo[d] <= x[p, d] <= hi[d]):
                nout += 1
                break
    if nout:
        for p in range(n):
            inside = True
            for d in range(dim):
                if not (lo[d] <= x[p, d] <= hi[d]):
                    inside = False
            owner[p] = 0 if inside else -1
    return nout


@nb.njit(cache=True)
def _body_starts(body, nb_):
    """Start of each body's range (nb_ + 1 entries) and whether ``body`` is non-decreasing."""
    count = np.zeros(nb_ + 1, dtype=np.int64)
    grouped = True
    for p in range(body.shape[0]):
        count[body[p] + 1] += 1
        if p and body[p] < body[p - 1]:
            grouped = False
    for b in range(nb_):
        count[b + 1] += count[b]
    return count, grouped


@nb.njit(cache=True)
def _counting_sort(body, start):
    """Stable permutation putting the particles in body order (O(n))."""
    fill = start[:-1].copy()
    perm = np.empty(body.shape[0], dtype=np.int64)
    for p in range(body.shape[0]):
        b = body[p]
        perm[fill[b]] = p
        fill[b] += 1
    return perm
