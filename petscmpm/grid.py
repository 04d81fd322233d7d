"""The background grid: a uniform DMDA in 1D, 2D or 3D, its ghost layout and boundary conditions.

Nodes sit at ``lo + i*h``; cell ``c`` spans nodes ``c .. c+1`` in each direction and is owned
by the rank that owns its lowest-corner node, so a particle's owner follows from its cell.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from petscmpm.errors import UserError

FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")
BC_KINDS = ("free", "roller", "fixed")


class Grid:
    """Uniform DMDA; ``da`` has ``dim`` dofs per node, ``dm_with_dof(k)`` gives the same
    layout with k dofs (P2G accumulation, G2P read-back)."""

    def __init__(self, comm, dim, lo, hi, h, stencil_width, bcs, ownership=None):
        """``ownership``: nodes per rank along each direction (PETSc's ownership ranges),
        as a load balance chose them (petscmpm.balance); None = PETSc's even split."""
        self.comm = comm
        self.dim = dim
        self.lo = np.asarray(lo, dtype=float)
        self.hi = np.asarray(hi, dtype=float)
        self.h = float(h)
        span = (self.hi - self.lo) / self.h
        ncells = np.rint(span).astype(int)
        if np.any(np.abs(span - ncells) > 1e-9 * np.maximum(span, 1.0)) or np.any(ncells < 1):
            box = " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(self.lo, self.hi, strict=True))
            raise UserError(f"option -mpm_h: value {h!r} is not allowed; the domain {box} m "
                            "must hold a whole number of cells of size h")
        self.ncells = tuple(int(n) for n in ncells)
        self.ncells_array = np.asarray(self.ncells, dtype=np.int64)  # for the kernels
        self.nnodes = tuple(n + 1 for n in self.ncells)
        self.stencil_width = int(stencil_width)
        procs = proc_layout(self.nnodes, comm.getSize(), self.stencil_width)
        if ownership is not None:
            ownership = [np.asarray(o, dtype=np.int64) for o in ownership]
            procs = tuple(len(o) for o in ownership)
        if procs is None:  # PETSc would fail on some ranks only (a hang on the others)
            raise UserError(
                f"option -mpm_h: value {h!r} is not allowed on {comm.getSize()} ranks; the grid "
                f"has {' x '.join(map(str, self.nnodes))} nodes and a direction split over "
                f"several ranks needs at least {self.stencil_width} nodes per rank (the shape's "
                "stencil): use a smaller -mpm_h or fewer ranks")
        self.da = PETSc.DMDA().create(
            dim=dim, dof=dim, sizes=self.nnodes, proc_sizes=procs,
            boundary_type=(PETSc.DM.BoundaryType.NONE,) * dim,
            stencil_type=PETSc.DMDA.StencilType.BOX,
            stencil_width=self.stencil_width, comm=comm,
            ownership_ranges=None if ownership is None else tuple(
                tuple(int(v) for v in o) for o in ownership))
        self.da.setName("grid")
        self.da.setUniformCoordinates(*[v for d in range(dim) for v in (self.lo[d], self.hi[d])])
        self._dms = {dim: self.da}
        (gs, gm) = self.da.getGhostCorners()
        self.ghost_start = np.array(gs[:dim], dtype=np.int64)
        self.ghost_size = np.array(gm[:dim], dtype=np.int64)
        # coordinates of the ghosted local nodes, x fastest: lo + h (local index + start)
        axes = [self.lo[d] + self.h * (np.arange(self.ghost_size[d]) + self.ghost_start[d])
                for d in range(dim)]
        self.local_nodes = np.ascontiguousarray(np.stack(
            np.meshgrid(*axes[::-1], indexing="ij")[::-1], axis=-1).reshape(-1, dim))
        ranges = self.da.getRanges()
        self.owned_start = np.array([r[0] for r in ranges], dtype=np.int64)
        self.owned_end = np.array([r[1] for r in ranges], dtype=np.int64)
        # cumulative node ownership per direction -> owner rank of a cell
        self._own_ends = [np.cumsum(np.asarray(lx, dtype=np.int64))
                          for lx in self.da.getOwnershipRanges()]
        self._proc_sizes = [len(e) for e in self._own_ends]
        # owner rank of a cell = sum_d cell_proc[d][c_d] (rank strides folded in)
        stride = 1
        self.cell_rank_offset = np.zeros((dim, max(self.ncells)), dtype=np.int64)
        for d in range(dim):
            c = np.arange(self.ncells[d])
            self.cell_rank_offset[d, : self.ncells[d]] = stride * np.searchsorted(
                self._own_ends[d], c, side="right")
            stride *= self._proc_sizes[d]
        self.bcs = dict(bcs)
        self.bc_mask = self._bc_mask()
        self.face_mask = self.bc_mask.copy()  # the faces' share (regions add to it)
        # prescribed nodal velocity on constrained components (region BCs; 0 = fixed)
        self.bc_velocity = np.zeros_like(self.bc_mask)

    def dm_with_dof(self, dof):
        """A DMDA with the same layout and ``dof`` values per node (made once, then kept)."""
        if dof not in self._dms:
            dm = self.da.duplicate(dof=dof)
            dm.setName(f"grid_dof{dof}")
            self._dms[dof] = dm
        return self._dms[dof]

    # ------------------------------------------------------------------ layout
    @property
    def owned_shape(self):
        """Shape of an owned (global) array, slowest index first: (ym, xm)."""
        return tuple(int(e - s) for s, e in zip(self.owned_start[::-1], self.owned_end[::-1],
                                                strict=True))

    @property
    def cell_count(self) -> int:
        return int(np.prod(self.ncells))

    def owned_node_coordinates(self):
        """Coordinates of owned nodes, shape owned_shape + (dim,)."""
        axes = [self.lo[d] + self.h * np.arange(self.owned_start[d], self.owned_end[d])
                for d in range(self.dim)]
        mesh = np.meshgrid(*axes[::-1], indexing="ij")[::-1]
        return np.stack(mesh, axis=-1)

    def owned_local_nodes(self):
        """Ghosted-local index of each owned node, in the owned (global) order (x fastest)."""
        gs, gm = self.ghost_start, self.ghost_size
        axes = [np.arange(self.owned_start[d], self.owned_end[d]) - gs[d]
                for d in range(self.dim)]
        local = np.zeros([len(a) for a in axes[::-1]], dtype=np.int64)
        stride = 1
        for d in range(self.dim):  # index = i + j gx + k gx gy, slowest direction first
            shape = [1] * self.dim
            shape[self.dim - 1 - d] = len(axes[d])
            local += axes[d].reshape(shape) * stride
            stride *= int(gm[d])
        return local.reshape(-1)

    def owner_rank_of_cells(self, cells):
        """Rank that owns each cell; ``cells`` has shape (n, dim) of integer cell indices."""
        return owner_of_cells(cells, self._own_ends)

    def owned_cells(self):
        """Integer index ranges (start, end) per direction of the cells this rank owns."""
        start = self.owned_start.copy()
        end = np.minimum(self.owned_end, np.array(self.ncells, dtype=np.int64))
        return start, end

    # ------------------------------------------------------------ boundaries
    def _bc_mask(self):
        """Per owned node and component: 1 where the velocity is free, 0 where constrained."""
        mask = np.ones(self.owned_shape + (self.dim,), dtype=float)
        for d in range(self.dim):
            for side, face in ((0, FACES[2 * d]), (1, FACES[2 * d + 1])):
                kind = self.bcs.get(face, "free")
                node = 0 if side == 0 else self.nnodes[d] - 1
                if not (self.owned_start[d] <= node < self.owned_end[d]):
                    continue
                sl = [slice(None)] * self.dim
                sl[d] = node - self.owned_start[d]
                sl = tuple(sl[::-1])
                if kind == "fixed":
                    mask[sl] = 0.0
                elif kind == "roller":
                    mask[sl + (d,)] = 0.0
        return mask

    def inside(self, x):
        """Boolean per particle: is the position inside the closed grid box?"""
        return np.all((x >= self.lo) & (x <= self.hi), axis=1)

    def cell_of(self, x):
        """Cell index per particle (n, dim); a point on the upper face belongs to the last cell."""
        c = np.floor((x - self.lo) / self.h).astype(np.int64)
        return np.clip(c, 0, np.array(self.ncells, dtype=np.int64) - 1)


def owner_of_cells(cells, own_ends):
    """Rank owning each cell (n, dim) under the cumulative node ownership ``own_ends`` per
    direction (a cell is its lower-left node's; ranks numbered x fastest)."""
    rank = np.zeros(cells.shape[0], dtype=np.int64)
    stride = 1
    for d, ends in enumerate(own_ends):
        rank += stride * np.searchsorted(ends, cells[:, d], side="right")
        stride *= len(ends)
    return rank


def proc_layout(nnodes, size, stencil):
    """Ranks per direction for the DMDA: in 2D PETSc's own choice (m = round(sqrt(M size /
    N)) lowered to a divisor of size, swapped with n when M > N and m < n) when every rank
    then owns at least ``stencil`` nodes in each direction split over several ranks, else
    the squarest layout that does; in 3D the layout with the fewest ghost nodes (the least
    block surface) among those that fit; None if none fits."""
    need = max(stencil, 1)

    def fits(p):  # PETSc's rule: a direction split over q > 1 ranks needs n/q >= s
        return all(q == 1 or n // q >= need for n, q in zip(nnodes, p, strict=True))

    if len(nnodes) == 1:
        return (size,) if fits((size,)) else None
    if len(nnodes) == 3:
        ok = [p for p in factorizations(size, 3) if fits(p)]

        def surface(p):  # faces of one block, nodes: what its ghost exchange moves
            b = [n / q for n, q in zip(nnodes, p, strict=True)]
            # ties: split the slowest direction first (a contiguous owned block, ghosts.py)
            return (b[0] * b[1] + b[1] * b[2] + b[0] * b[2], [-q for q in p[::-1]])

        return min(ok, key=surface) if ok else None
    M, N = nnodes
    m = max(int(0.5 + (M * size / N) ** 0.5), 1)
    while size % m:
        m -= 1
    n = size // m
    if M > N and m < n:  # as PETSc's DMSetUp_DA_2D does
        m, n = n, m
    if fits((m, n)):
        return (m, n)
    options = [(q, size // q) for q in range(1, size + 1) if size % q == 0]
    ok = [p for p in options if fits(p)]
    return min(ok, key=lambda p: abs(M / p[0] - N / p[1])) if ok else None


def factorizations(size, dim):
    """Every way to write ``size`` as a product of ``dim`` ranks per direction (tuples)."""
    if dim == 1:
        return [(size,)]
    return [(q, *rest) for q in range(1, size + 1) if size % q == 0
            for rest in factorizations(size // q, dim - 1)]
