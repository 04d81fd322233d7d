"""The ghost exchange of a DMDA's ghosted local and global vectors, without copying the
owned values where the layout allows it.

A P2G accumulates into the ghosted local vector and DMLocalToGlobal(ADD) sums it into the
global one: the global vector zeroed, every owned value copied across, the ghost values
sent to their owners; a G2P reads the ghosted local vector that DMGlobalToLocal filled,
again copying every owned value.  On one rank these copies are most of what separates a
rank's step from the serial one (docs/performance.md: 4.3 ms of a 34 ms step at 1e6
particles, the linear step's 2-rank efficiency 0.87 while two copies of the same-work C
kernel keep 0.99).

Where a rank's owned nodes are one contiguous block of its ghosted local array — 1D, and
2D with the x direction not split (a 1 x P layout: the owned rows between the ghost rows)
— the global vector is placed on that block (VecPlaceArray): the owned values are never
copied, and the exchange moves the ghost rows only (a VecScatter of the ghost entries:
ADD into their owners' blocks, or INSERT from them).  Other layouts use the DMDA's own
exchange.  The sums are those of DMLocalToGlobal (the owner's value, then the ghosts').
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc


class GhostExchange:
    """``add_ghosts``: glob <- the owned sums of loc (DMLocalToGlobal ADD into a zeroed
    glob); ``fill_ghosts``: loc <- glob with its ghost values (DMGlobalToLocal)."""

    def __init__(self, dm, loc, glob):
        self.dm, self.loc, self.glob = dm, loc, glob
        self.aliased = False
        self._scatter = None
        if dm.getComm().getSize() == 1:
            return
        dim = dm.getDim()
        dof = dm.getDof()
        (xs, xm) = dm.getCorners()
        (gxs, gxm) = dm.getGhostCorners()
        sizes = dm.getSizes()
        # contiguous owned block: every direction but the slowest spans the whole grid
        if any(gxs[d] != 0 or gxm[d] != sizes[d] or xm[d] != sizes[d] for d in range(dim - 1)):
            return
        s = dim - 1  # the slowest direction (y in 2D, x in 1D)
        row = dof * int(np.prod(sizes[:s]))  # values in one slab of the slowest direction
        start = (xs[s] - gxs[s]) * row
        nown = xm[s] * row
        if nown != glob.getLocalSize() or loc.getSize() != gxm[s] * row:
            return
        self._owned = loc.getArray()[start:start + nown]  # kept alive: glob's memory
        glob.placeArray(self._owned)
        self.aliased = True
        # the ghost slabs: local entries outside the owned block -> their owners' entries
        ends = np.cumsum(dm.getOwnershipRanges()[s])  # slab ranges of the ranks along s
        lstarts = np.concatenate([[0], ends[:-1]])
        gstarts = np.array(glob.getOwnershipRanges()[:-1], dtype=np.int64)
        loc_idx, glob_idx = [], []
        for k in list(range(gxs[s], xs[s])) + list(range(xs[s] + xm[s], gxs[s] + gxm[s])):
            q = int(np.searchsorted(ends, k, side="right"))  # owner of slab k
            first = (k - gxs[s]) * row
            loc_idx.append(np.arange(first, first + row, dtype=np.int64))
            g0 = gstarts[q] + (k - lstarts[q]) * row
            glob_idx.append(np.arange(g0, g0 + row, dtype=np.int64))
        li = np.concatenate(loc_idx) if loc_idx else np.zeros(0, dtype=np.int64)
        gi = np.concatenate(glob_idx) if glob_idx else np.zeros(0, dtype=np.int64)
        is_l = PETSc.IS().createGeneral(li.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
        is_g = PETSc.IS().createGeneral(gi.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
        self._scatter = PETSc.Scatter().create(loc, is_l, glob, is_g)

    def add_ghosts(self):
        """The owned sums into glob.  Collective."""
        if not self.aliased:
            self.glob.zeroEntries()
            self.dm.localToGlobal(self.loc, self.glob, addv=PETSc.InsertMode.ADD_VALUES)
            return
        self._scatter.scatter(self.loc, self.glob, addv=PETSc.InsertMode.ADD_VALUES,
                              mode=PETSc.ScatterMode.FORWARD)

    def fill_ghosts(self):
        """loc <- glob and the neighbours' owned values on the ghost nodes.  Collective."""
        if not self.aliased:
            self.dm.globalToLocal(self.glob, self.loc)
            return
        self._scatter.scatter(self.glob, self.loc, addv=PETSc.InsertMode.INSERT_VALUES,
                              mode=PETSc.ScatterMode.REVERSE)
