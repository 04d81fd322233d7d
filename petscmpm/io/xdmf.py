"""Particles and grid fields to one HDF5 file (h5py) with XDMF 3 indexes for ParaView and
meshio.

Everything is gathered to rank 0, which alone writes (pip's h5py is serial).  Particles are
written sorted by id, so a file does not depend on the number of ranks.  Layout:
    /particles/<step>/{points, cells, id, <field>...}    /grid/<step>/{mass, velocity}
    /grid_mesh/{points, cells}                           (the grid's nodes and cells, once)
Two XDMF files, rewritten after every output, each one temporal collection of uniform grids
(what meshio's ``TimeSeriesReader`` reads: one collection, a topology with its
connectivity, one DataItem per attribute):
    STEM.xdmf       particles: Polyvertex with connectivity, attributes id (integer),
                    position (the moving points again as per-step point data: meshio takes
                    the mesh from the first step only) and the fields asked for
    STEM_grid.xdmf  grid nodes: Hexahedron cells in 3D, Quadrilateral in 2D, Polyvertex in
                    1D; mass, velocity
"""

from __future__ import annotations

import os

import numpy as np
from petsc4py import PETSc


def _pad3(a):
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out


def _tensor9(a, dim):
    out = np.zeros((a.shape[0], 3, 3))
    out[:, :dim, :dim] = a.reshape(-1, dim, dim)
    return out.reshape(-1, 9)


def xdmf_array(a, dim):
    """A particle field as ParaView wants it: scalars as (n,), vectors as (n, 3), tensors
    as (n, 9); other block sizes stay as they are (written, but not indexed as attributes)."""
    bs = a.shape[1]
    if bs == 1:
        return a[:, 0]
    if bs == dim:
        return _pad3(a)
    if bs == dim * dim:
        return _tensor9(a, dim)
    return a


def block_mesh(grid, start, end):
    """Points (x fastest) and cells of the block of grid nodes [start, end) per direction:
    one vertex per node in 1D, quadrilaterals counter-clockwise in 2D, hexahedra in 3D
    (VTK/XDMF order: the lower face counter-clockwise, then the upper one)."""
    dim = grid.dim
    start, end = np.asarray(start, dtype=np.int64), np.asarray(end, dtype=np.int64)
    n = end - start
    axes = [grid.lo[d] + grid.h * np.arange(start[d], end[d]) for d in range(dim)]
    mesh = np.meshgrid(*axes[::-1], indexing="ij")[::-1]
    pts = np.zeros((int(np.prod(n)), 3))
    for d in range(dim):
        pts[:, d] = mesh[d].reshape(-1)
    if dim == 1:
        return pts, np.arange(n[0], dtype=np.int64)[:, None]
    stride = np.cumprod([1, *n[:-1]])
    cell_axes = [np.arange(k - 1) for k in n]
    low = sum(np.meshgrid(*cell_axes[::-1], indexing="ij")[::-1][d] * stride[d]
              for d in range(dim)).reshape(-1)
    sx, sy = stride[0], stride[1]
    quad = [0, sx, sx + sy, sy]  # counter-clockwise in the x-y plane
    corners = quad if dim == 2 else quad + [c + stride[2] for c in quad]
    return pts, (low[:, None] + np.asarray(corners)[None, :]).astype(np.int64)


def grid_topology(dim, path, nn, nc):
    """The XDMF Topology of a grid block written by ``block_mesh`` (nn nodes, nc cells)."""
    if dim == 1:
        return (f'<Topology TopologyType="Polyvertex" NumberOfElements="{nn}" '
                f'NodesPerElement="1">{_item(path, f"{nn} 1", "Int")}</Topology>')
    kind, corners = ("Quadrilateral", 4) if dim == 2 else ("Hexahedron", 8)
    return (f'<Topology TopologyType="{kind}" NumberOfElements="{nc}">'
            f'{_item(path, f"{nc} {corners}", "Int")}</Topology>')


def keep_steps_before(h5name, step):
    """Drop the outputs at ``step`` and later from file ``h5name``; the (step, time,
    particles) of those kept."""
    import h5py

    with h5py.File(h5name, "a") as f:
        for group in ("particles", "grid"):
            g = f.require_group(group)
            for key in list(g):
                if int(key) >= step:
                    del g[key]
        return [(int(key), float(f["particles"][key].attrs["time"]),
                 f["particles"][key]["points"].shape[0]) for key in sorted(f["particles"])]


def write_indexes(stem, incomplete, pgrids, ggrids):
    """STEM.xdmf and STEM_grid.xdmf, each a temporal collection of the given grids, written
    atomically; an ``incomplete`` run's reason as a comment at the top."""
    note = "" if incomplete is None else \
        f"<!-- incomplete output ({incomplete.replace('--', '- -')}) -->\n"
    for suffix, name, grids in (("", "particles", pgrids), ("_grid", "grid", ggrids)):
        text = ('<?xml version="1.0" ?>\n' + note + '<Xdmf Version="3.0"><Domain>\n'
                f'<Grid Name="{name}" GridType="Collection" CollectionType="Temporal">\n'
                + "\n".join(grids) + "\n</Grid>\n</Domain></Xdmf>\n")
        tmp = stem + suffix + ".xdmf.tmp"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, stem + suffix + ".xdmf")


def _item(path, dims, number="Float", precision=8):
    return (f'<DataItem Format="HDF" NumberType="{number}" Precision="{precision}" '
            f'Dimensions="{dims}">{path}</DataItem>')


class OutputWriter:
    def __init__(self, sim, stem, names):
        self.sim = sim
        self.stem = stem
        self.names = list(names)
        self.h5name = stem + ".h5"
        self.steps = []  # (step, time, n_particles)
        da = sim.assembly.da
        self.natural = da.createNaturalVec()
        self.scatter, self.zero = PETSc.Scatter.toZero(self.natural)
        resuming = sim.continuing and os.path.isfile(self.h5name)
        if sim.mpi.rank == 0 and not resuming:
            import h5py
            d = os.path.dirname(os.path.abspath(self.h5name))
            os.makedirs(d, exist_ok=True)
            with h5py.File(self.h5name, "w") as f:
                f.attrs["case"] = sim.case_name
                f.attrs["dim"] = sim.dim
                f.attrs["grid_lo"] = np.asarray(sim.grid.lo, dtype=float)
                f.attrs["grid_h"] = float(sim.grid.h)
                f.attrs["grid_nnodes"] = np.asarray(sim.grid.nnodes, dtype=np.int64)
        self.incomplete = "running"  # until the run finishes: see mark()
        self._set_complete()
        sim.mpi.Barrier()

    def mark(self, status, reason=None):
        """Record how the run ended: the HDF5 attribute ``complete`` (1 only for a finished
        run) with ``status`` and the reason, and an XDMF comment when it did not finish, so
        that a killed or failed run never looks finished.  Collective."""
        self.incomplete = None if status == "finished" else f"{status}: {reason or ''}"
        self._set_complete()
        if self.sim.mpi.rank == 0 and self.steps:
            self._write_index()
        self.sim.mpi.Barrier()

    def _set_complete(self):
        if self.sim.mpi.rank != 0 or not os.path.isfile(self.h5name):
            return
        import h5py

        with h5py.File(self.h5name, "a") as f:
            f.attrs["complete"] = int(self.incomplete is None)
            f.attrs["status"] = "finished" if self.incomplete is None else self.incomplete

    def adopt(self, old):
        """Continue what ``old`` (the writer of this run before a rebuild on other
        ownership ranges) wrote: its steps stay in the index.  Collective."""
        self.steps = old.steps
        self.incomplete = old.incomplete

    def resume(self, step):
        """Continue the file of an interrupted run: keep its outputs before ``step`` (the
        restart step is written again), drop the later ones.  Collective."""
        sim = self.sim
        if sim.mpi.rank == 0:
            self.steps = keep_steps_before(self.h5name, step)
        self.incomplete = "running"
        self._set_complete()
        sim.mpi.Barrier()

    def _grid_fields(self):
        """Mass and velocity at every node, natural (x fastest) order, on rank 0."""
        sim = self.sim
        sim.map_to_grid()
        sim.assembly.da.globalToNatural(sim.assembly.glob, self.natural)
        self.scatter.scatter(self.natural, self.zero, addv=PETSc.InsertMode.INSERT_VALUES,
                             mode=PETSc.ScatterMode.FORWARD)
        if sim.mpi.rank != 0:
            return None
        g = self.zero.getArray(readonly=True).reshape(-1, sim.assembly.dof)
        g = sim.field_layout.node_sum(g)  # the bodies' velocity fields summed
        m = g[:, 0].copy()
        with np.errstate(invalid="ignore", divide="ignore"):
            vel = np.where(m[:, None] > 0, g[:, 1 : 1 + sim.dim] / m[:, None], 0.0)
        return m, vel

    def write(self, step, time):
        """Write the particles and the grid at this step (collective)."""
        sim = self.sim
        parts = sim.gather_fields(["x"] + self.names)
        grid = self._grid_fields()
        if sim.mpi.rank == 0:
            import h5py
            key = f"{step:08d}"
            with h5py.File(self.h5name, "a") as f:
                gp = f.require_group("particles").create_group(key)
                gp.attrs["time"] = time
                gp["points"] = _pad3(parts["x"])
                gp["cells"] = np.arange(parts["x"].shape[0], dtype=np.int64)[:, None]
                gp["id"] = parts["id"][:, 0].astype(np.int64)
                for name in self.names:
                    gp[name] = xdmf_array(parts[name].astype(float), sim.dim)
                gg = f.require_group("grid").create_group(key)
                gg.attrs["time"] = time
                gg["mass"] = grid[0]
                gg["velocity"] = _pad3(grid[1])
                if "grid_mesh" not in f:
                    pts, cells = block_mesh(sim.grid, np.zeros(sim.dim), sim.grid.nnodes)
                    gm = f.create_group("grid_mesh")
                    gm["points"], gm["cells"] = pts, cells
            self.steps.append((step, time, parts["x"].shape[0]))
            self._write_index()
        sim.mpi.Barrier()

    # ---------------------------------------------------------------- XDMF
    def _attr(self, path, name, arr_shape, center, number="Float"):
        n, bs = arr_shape
        kind = {1: "Scalar", 3: "Vector", 9: "Tensor"}[bs]
        dims = f"{n}" if bs == 1 else f"{n} {bs}"
        return (f'<Attribute Name="{name}" AttributeType="{kind}" Center="{center}">'
                f"{_item(path, dims, number)}</Attribute>")

    def _write_index(self):
        sim = self.sim
        h5 = os.path.basename(self.h5name)
        dim = sim.dim
        pgrids, ggrids = [], []
        nn = int(np.prod(sim.grid.nnodes))
        nc = int(np.prod(np.asarray(sim.grid.nnodes) - 1))
        gtopo = grid_topology(dim, f"{h5}:/grid_mesh/cells", nn, nc)
        ggeom = f'<Geometry GeometryType="XYZ">{_item(f"{h5}:/grid_mesh/points", f"{nn} 3")}' \
            "</Geometry>"
        for step, time, n in self.steps:
            key = f"{step:08d}"
            pre = f"{h5}:/particles/{key}"
            attrs = [self._attr(f"{pre}/id", "id", (n, 1), "Node", "Int"),
                     self._attr(f"{pre}/points", "position", (n, 3), "Node")]
            for name in self.names:
                bs = sim.particles.fields[name][0]
                bs = 1 if bs == 1 else 3 if bs == dim else 9 if bs == dim * dim else 0
                if bs == 0:
                    continue
                attrs.append(self._attr(f"{pre}/{name}", name, (n, bs), "Node"))
            pgrids.append(
                f'<Grid Name="particles_{key}" GridType="Uniform"><Time Value="{time!r}"/>'
                f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" '
                f'NodesPerElement="1">{_item(f"{pre}/cells", f"{n} 1", "Int")}</Topology>'
                f'<Geometry GeometryType="XYZ">{_item(f"{pre}/points", f"{n} 3")}</Geometry>'
                f"{''.join(attrs)}</Grid>")
            gattrs = (self._attr(f"{h5}:/grid/{key}/mass", "mass", (nn, 1), "Node")
                      + self._attr(f"{h5}:/grid/{key}/velocity", "velocity", (nn, 3), "Node"))
            ggrids.append(f'<Grid Name="grid_{key}" GridType="Uniform"><Time Value="{time!r}"/>'
                          f"{gtopo}{ggeom}{gattrs}</Grid>")
        write_indexes(self.stem, self.incomplete, pgrids, ggrids)
