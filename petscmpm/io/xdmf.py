"""Particles and grid fields to one HDF5 file (h5py) with an XDMF 3 index for ParaView.

Everything is gathered to rank 0, which alone writes (pip's h5py is serial).  Particles are
written sorted by id, so a file does not depend on the number of ranks.  Layout:
    /particles/<step>/{points, id, <field>...}    /grid/<step>/{mass, velocity}
The XDMF file holds two temporal collections, "particles" (Polyvertex) and "grid"
(2DCoRectMesh in 2D, Polyvertex nodes in 1D), and is rewritten after every output.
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
        sim.mpi.Barrier()

    def resume(self, step):
        """Continue the file of an interrupted run: keep its outputs before ``step`` (the
        restart step is written again), drop the later ones.  Collective."""
        sim = self.sim
        if sim.mpi.rank == 0:
            import h5py

            with h5py.File(self.h5name, "a") as f:
                kept = []
                for group in ("particles", "grid"):
                    g = f.require_group(group)
                    for key in list(g):
                        if int(key) >= step:
                            del g[key]
                for key in sorted(f["particles"]):
                    gp = f["particles"][key]
                    kept.append((int(key), float(gp.attrs["time"]), gp["points"].shape[0]))
            self.steps = kept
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
                gp["id"] = parts["id"][:, 0]
                for name in self.names:
                    gp[name] = xdmf_array(parts[name].astype(float), sim.dim)
                gg = f.require_group("grid").create_group(key)
                gg.attrs["time"] = time
                gg["mass"] = grid[0]
                gg["velocity"] = _pad3(grid[1])
                if sim.dim == 1:
                    x = sim.grid.lo[0] + sim.grid.h * np.arange(sim.grid.nnodes[0])
                    gg["points"] = _pad3(x[:, None])
            self.steps.append((step, time, parts["x"].shape[0]))
            self._write_index()
        sim.mpi.Barrier()

    # ---------------------------------------------------------------- XDMF
    def _attr(self, path, name, arr_shape, center):
        n, bs = arr_shape
        kind = {1: "Scalar", 3: "Vector", 9: "Tensor"}[bs]
        dims = f"{n}" if bs == 1 else f"{n} {bs}"
        return (f'<Attribute Name="{name}" AttributeType="{kind}" Center="{center}">'
                f'<DataItem Format="HDF" NumberType="Float" Precision="8" Dimensions="{dims}">'
                f"{path}</DataItem></Attribute>")

    def _write_index(self):
        sim = self.sim
        h5 = os.path.basename(self.h5name)
        dim = sim.dim
        pgrids, ggrids = [], []
        for step, time, n in self.steps:
            key = f"{step:08d}"
            attrs = [self._attr(f"{h5}:/particles/{key}/id", "id", (n, 1), "Node")]
            for name in self.names:
                bs = sim.particles.fields[name][0]
                bs = 1 if bs == 1 else 3 if bs == dim else 9 if bs == dim * dim else 0
                if bs == 0:
                    continue
                attrs.append(self._attr(f"{h5}:/particles/{key}/{name}", name, (n, bs), "Node"))
            pgrids.append(
                f'<Grid Name="particles_{key}" GridType="Uniform"><Time Value="{time!r}"/>'
                f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1"/>'
                f'<Geometry GeometryType="XYZ"><DataItem Format="HDF" NumberType="Float" '
                f'Precision="8" Dimensions="{n} 3">{h5}:/particles/{key}/points</DataItem>'
                f"</Geometry>{''.join(attrs)}</Grid>")
            nn = int(np.prod(sim.grid.nnodes))
            gattrs = (self._attr(f"{h5}:/grid/{key}/mass", "mass", (nn, 1), "Node")
                      + self._attr(f"{h5}:/grid/{key}/velocity", "velocity", (nn, 3), "Node"))
            if dim == 2:
                nx, ny = sim.grid.nnodes
                topo = (f'<Topology TopologyType="2DCoRectMesh" Dimensions="{ny} {nx}"/>'
                        '<Geometry GeometryType="ORIGIN_DXDY">'
                        '<DataItem Format="XML" NumberType="Float" Dimensions="2">'
                        f"{float(sim.grid.lo[1])!r} {float(sim.grid.lo[0])!r}</DataItem>"
                        '<DataItem Format="XML" NumberType="Float" Dimensions="2">'
                        f"{float(sim.grid.h)!r} {float(sim.grid.h)!r}</DataItem></Geometry>")
            else:
                topo = (f'<Topology TopologyType="Polyvertex" NumberOfElements="{nn}" '
                        'NodesPerElement="1"/><Geometry GeometryType="XYZ">'
                        f'<DataItem Format="HDF" NumberType="Float" Precision="8" '
                        f'Dimensions="{nn} 3">{h5}:/grid/{key}/points</DataItem></Geometry>')
            ggrids.append(f'<Grid Name="grid_{key}" GridType="Uniform"><Time Value="{time!r}"/>'
                          f"{topo}{gattrs}</Grid>")
        text = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>\n'
                '<Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
                + "\n".join(pgrids) + "\n</Grid>\n"
                '<Grid Name="grid" GridType="Collection" CollectionType="Temporal">\n'
                + "\n".join(ggrids) + "\n</Grid>\n</Domain></Xdmf>\n")
        tmp = self.stem + ".xdmf.tmp"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, self.stem + ".xdmf")
