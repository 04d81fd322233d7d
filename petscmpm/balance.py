"""Dynamic load balancing: DMDA ownership ranges that follow the particles.

A landslide moves its mass across the domain; with the DMDA's even split the ranks under
the source area go idle while those under the debris carry it.  Every
``-mpm_balance_interval`` steps the ranks compare their loads (particle counts); when the
largest exceeds ``-mpm_balance_tolerance`` times the mean, new ownership ranges are cut from the
particles per grid slab along each axis (prefix sums of the slab counts, every rank keeping
at least the stencil's width of nodes), and the simulation is rebuilt on them: the grid, its
vectors and every object that holds grid layout (stepper, assembly, couplings, filter,
output) come from the same set-up code as at the start, and the particles and the run's
state pass over in memory as a restart would read them from a checkpoint
(``io.checkpoint.local_state``; no rank gathers anything), then migrate to their new
owners.  Nothing that persists between explicit steps lives on the grid, so the rebuilt
run differs from the unbalanced one only in who sums what (round-off).

``-mpm_balance_weight time`` balances measured work instead of counts: each particle weighs
its rank's compute seconds per particle since the last check (a Mohr-Coulomb return on a
yielding point costs several elastic updates), so the cuts follow the expensive region;
the trigger then compares the ranks' compute seconds.

The rank layout (ranks per axis) is chosen again at each rebalance among the
factorisations of the rank count: the one whose ranges give the smallest largest count
(each candidate's counts are exact: every rank classifies its particles, one allreduce of
a rank-count vector per candidate).  Along one axis the cuts put each rank within one
slab's particles of the mean; on a P = p × q layout the cuts balance the rows and the
columns of ranks, not each rank (a corner of dense material can stay on one rank).
"""

from __future__ import annotations

import time as wallclock

import numpy as np

from petscmpm.errors import UserError
from petscmpm.grid import factorizations, owner_of_cells
from petscmpm.options import Option

OPTIONS = (
    Option("mpm_balance_interval", "int", 0, "dynamic load balancing: every K steps compare "
           "the ranks' loads and, above the tolerance, cut new DMDA ownership ranges from "
           "the particles per grid slab and rebuild the grid (0 = never; explicit and "
           "genalpha steppers; docs/balance.md)", minimum=0),
    Option("mpm_balance_tolerance", "real", 1.2, "rebalance when the largest rank's load "
           "exceeds this times the mean", minimum=1.0),
    Option("mpm_balance_weight", "choice", "particles", "the load balanced: particles (each "
           "counts 1) or time (each weighs its rank's measured compute time per particle "
           "since the last check: plastic points cost more than elastic ones)",
           choices=("particles", "time")),
)
# the phases whose time is a rank's own work (no collective inside that waits for others
# beyond the P2G/G2P ghost exchange)
COMPUTE_PHASES = ("Shape", "Filter", "P2G", "Grid update", "G2P", "Material")
STEPPERS = ("explicit", "genalpha")


def split_slabs(counts, parts, min_nodes):
    """Nodes per rank along one axis (``parts`` entries summing to len(counts) + 1) from the
    particles per cell slab ``counts``: rank k owns cells [c_k, c_{k+1}) (the last also
    the closing node); c_k is the slab boundary whose prefix sum is nearest k/parts of the
    total, then moved as little as needed for every rank to own ``min_nodes`` nodes."""
    nc = len(counts)
    prefix = np.concatenate([[0], np.cumsum(np.asarray(counts, dtype=np.float64))])
    total = prefix[-1]
    cuts = np.zeros(parts + 1, dtype=np.int64)
    cuts[parts] = nc + 1  # node count: the last rank owns the closing node
    for k in range(1, parts):
        target = total * k / parts
        j = int(np.searchsorted(prefix, target))  # prefix[j-1] < target <= prefix[j]
        if j > 0 and target - prefix[j - 1] <= prefix[min(j, nc)] - target:
            j -= 1
        cuts[k] = min(j, nc)
    for k in range(1, parts):  # at least min_nodes per rank, forward then backward
        cuts[k] = max(cuts[k], cuts[k - 1] + min_nodes)
    for k in range(parts - 1, 0, -1):
        cuts[k] = min(cuts[k], cuts[k + 1] - min_nodes)
    sizes = np.diff(cuts)
    if cuts[0] < 0 or np.any(sizes < min_nodes):
        return None
    return sizes


class LoadBalance:
    """The balancing of one run: when to look, whether to cut, the history (summary)."""

    def __init__(self, reader, sim):
        reader.declare(*OPTIONS)
        self.interval = reader.get("mpm_balance_interval")
        self.tolerance = reader.get("mpm_balance_tolerance") if self.interval else None
        if self.interval and sim.stepper.name not in STEPPERS:
            raise UserError(f"option -mpm_balance_interval: value {self.interval} is not "
                            f"allowed with -mpm_stepper {sim.stepper.name}; balancing "
                            f"rebuilds the grid between explicit steps ({'|'.join(STEPPERS)})")
        self.weight = reader.get("mpm_balance_weight") if self.interval else "particles"
        self.history = []  # (step, time, max/mean before, after or None)
        self.rebalances = 0
        self.seconds = 0.0
        self._work0 = 0.0  # this rank's compute seconds at the last check

    def _loads(self, sim):
        """Every rank's particle count and load, and this rank's weight per particle: the
        counts and 1, or (time) the compute seconds since the last check and those per
        particle.  Collective (one allgather)."""
        n = sim.particles.local_size
        work = sum(sim.timers.seconds.get(k, 0.0) for k in COMPUTE_PHASES)
        spent, self._work0 = work - self._work0, work
        counts, loads = np.asarray(sim.mpi.allgather((float(n), spent))).T
        # by particles, or before anything was measured (the first step is not timed)
        if self.weight == "particles" or loads.sum() <= 0.0:
            return counts, counts, 1.0
        return counts, loads, spent / max(n, 1)

    def due(self, step):
        return bool(self.interval) and step % self.interval == 0

    @staticmethod
    def imbalance(sim):
        """Largest rank's particle count over the mean (1 for an empty run).  Collective."""
        return _ratio(np.asarray(sim.mpi.allgather(float(sim.particles.local_size))))

    def ownership(self, sim, weight=1.0):
        """Ownership ranges (nodes per rank per axis) that balance the particles, each
        weighing ``weight`` (this rank's), or None when no layout fits.  Collective."""
        grid, mpi = sim.grid, sim.mpi
        with sim.particles.access(sim.particles.position_field) as x:
            cells = grid.cell_of(np.asarray(x))
        w = np.full(cells.shape[0], float(weight))
        hist = [np.bincount(cells[:, d], weights=w, minlength=grid.ncells[d])
                for d in range(grid.dim)]
        hist = [_sum(mpi, h) for h in hist]
        need = max(grid.stencil_width, 1)
        best = None
        for procs in factorizations(mpi.size, grid.dim):
            sizes = [split_slabs(hist[d], procs[d], need) if procs[d] > 1
                     else np.array([grid.nnodes[d]], dtype=np.int64)
                     for d in range(grid.dim)]
            if any(s is None for s in sizes):
                continue
            rank = owner_of_cells(cells, [np.cumsum(sz) for sz in sizes])
            counts = _sum(mpi, np.bincount(rank, weights=w, minlength=mpi.size))
            worst = counts.max()
            if best is None or worst < best[0]:
                best = (worst, sizes)
        if best is None:
            return None
        return [tuple(int(v) for v in s) for s in best[1]]

    def maybe_rebalance(self, sim):
        """At a due step: rebuild ``sim`` on balanced ranges if the imbalance exceeds the
        tolerance.  Collective."""
        counts, loads, weight = self._loads(sim)
        load, before = _ratio(loads), _ratio(counts)
        if load <= self.tolerance:
            self.history.append((sim.step_count, sim.time, before, None, load))
            return False
        t0 = wallclock.perf_counter()
        ranges = self.ownership(sim, weight)
        if ranges is None or ranges == [tuple(int(v) for v in o)
                                        for o in sim.grid.da.getOwnershipRanges()]:
            self.history.append((sim.step_count, sim.time, before, None, load))
            return False
        sim.rebuild(ranges)
        after = self.imbalance(sim)
        self.rebalances += 1
        self.seconds += wallclock.perf_counter() - t0
        self.history.append((sim.step_count, sim.time, before, after, load))
        return True

    def summary(self):
        """The imbalance over time and the rebalances' number and cost."""
        return {"interval": self.interval, "tolerance": self.tolerance,
                "weight": self.weight, "rebalances": self.rebalances,
                "rebalance_wall_s": self.seconds,
                "imbalance_max": max((h[2] for h in self.history), default=1.0),
                # imbalance: particles, max / mean; after: the same after a rebalance;
                # load: the balanced measure's (= imbalance by particles; by time the
                # compute seconds since the last check)
                "history": [{"step": s, "time": t, "imbalance": b, "after": a, "load": q}
                            for s, t, b, a, q in self.history]}


def _ratio(loads):
    """Largest over mean (1 when there is nothing)."""
    mean = loads.mean()
    return float(loads.max() / mean) if mean > 0 else 1.0


def _sum(mpi, a):
    out = np.empty_like(a)
    mpi.Allreduce(np.ascontiguousarray(a), out)
    return out


def encode(ranges):
    """Ownership ranges as a checkpoint's run scalar: 'n0,n1;m0,m1'."""
    return ";".join(",".join(str(v) for v in r) for r in ranges)


def decode(text, grid_nodes, size, stencil):
    """The ranges of ``encode`` if they fit this grid, rank count and stencil, else None."""
    if not text:
        return None
    try:
        ranges = [tuple(int(v) for v in part.split(",")) for part in str(text).split(";")]
    except ValueError:
        return None
    if len(ranges) != len(grid_nodes) or int(np.prod([len(r) for r in ranges])) != size:
        return None
    for r, n in zip(ranges, grid_nodes, strict=True):
        if sum(r) != n or (len(r) > 1 and min(r) < max(stencil, 1)):
            return None
    return ranges
