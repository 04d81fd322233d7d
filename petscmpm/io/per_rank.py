"""Output that scales with the ranks: every rank writes its own HDF5 file, rank 0 one XDMF
index (``-mpm_output_layout per_rank``).

No rank ever holds more than its own particles and grid block (the gathered layout of
petscmpm.io.xdmf sends everything to rank 0).  Parallel HDF5 would write one file
collectively, but h5py from PyPI is serial and Debian's MPI build of h5py is built against
OpenMPI, not the MPICH this code runs on; one file per rank needs neither.  Layout:
    STEM_rank<k>.h5: /particles/<step>/{points, cells, id, <field>...}  (this rank's,
                     sorted by id)   /grid/<step>/{mass, velocity}   /grid_mesh/{points,
                     cells}: the rank's owned nodes plus the next rank's first layer, so
                     that the pieces' cells tile the domain (a rebalance moves the block:
                     its mesh is /grid_mesh_<k>, named by each /grid/<step>'s "mesh")
    STEM.xdmf, STEM_grid.xdmf: a temporal collection of spatial collections, one uniform
                     grid per rank piece (empty pieces left out) — what ParaView reads.
meshio's XDMF reader takes one uniform grid per step, so ``python -m petscmpm.convert``
merges the pieces of each step (one step in memory at a time, offline) into VTU files or a
single-file XDMF series that meshio reads.
"""

from __future__ import annotations

import os

import numpy as np

from petscmpm.io.xdmf import (
    _item,
    _pad3,
    block_mesh,
    grid_topology,
    keep_steps_before,
    write_indexes,
    xdmf_array,
)


def piece_name(stem, rank):
    return f"{stem}_rank{rank:04d}.h5"


def pieces(stem):
    """The per-rank files of an output stem, in rank order ([] for the gathered layout)."""
    out = []
    while os.path.isfile(piece_name(stem, len(out))):
        out.append(piece_name(stem, len(out)))
    return out


def _grid_block(grid):
    """This rank's grid piece: the owned node ranges extended by one node upwards where
    another rank's block follows (those nodes are in the ghosted local array), as
    (start, end) per direction."""
    start = np.array(grid.owned_start, dtype=np.int64)
    end = np.minimum(np.array(grid.owned_end, dtype=np.int64) + 1,
                     np.array(grid.nnodes, dtype=np.int64))
    return start, end


class PerRankWriter:
    """The interface of io.xdmf.OutputWriter (write, mark, resume) on per-rank files."""

    layout = "per_rank"

    def __init__(self, sim, stem, names):
        import h5py

        self.sim = sim
        self.stem = stem
        self.names = list(names)
        self.rank, self.size = sim.mpi.rank, sim.mpi.size
        self.h5name = piece_name(stem, self.rank)
        self.steps = []  # (step, time, particles per rank, grid nodes/cells per rank)
        self.start, self.end = _grid_block(sim.grid)
        self.incomplete = "running"
        resuming = sim.continuing and os.path.isfile(self.h5name)
        found = sim.mpi.bcast(len(pieces(stem)) if self.rank == 0 else None)
        if resuming and found != self.size:
            from petscmpm.errors import UserError

            raise UserError(f"option -mpm_output_layout: value 'per_rank' is not allowed "
                            f"here; the interrupted run wrote {found} pieces and this one "
                            f"has {self.size} ranks (restart on {found}, or give a new "
                            "-mpm_output)")
        os.makedirs(os.path.dirname(os.path.abspath(self.h5name)), exist_ok=True)
        if not resuming:
            with h5py.File(self.h5name, "w") as f:
                f.attrs["case"] = sim.case_name
                f.attrs["dim"] = sim.dim
                f.attrs["rank"], f.attrs["ranks"] = self.rank, self.size
            # pieces of an earlier, wider run with this stem would join the index: remove
            if self.rank == 0:
                k = self.size
                while os.path.isfile(piece_name(stem, k)):
                    os.remove(piece_name(stem, k))
                    k += 1
        self.mesh = self._mesh_group()
        self._set_complete()
        sim.mpi.Barrier()

    def _mesh_group(self):
        """The group of this rank's file holding the mesh of its present grid block,
        written if no group has it yet: ``grid_mesh``, then ``grid_mesh_1``, ... as a
        rebalance (petscmpm.balance) moves the block; each grid output names its mesh."""
        import h5py

        pts, cells = block_mesh(self.sim.grid, self.start, self.end)
        with h5py.File(self.h5name, "a") as f:
            names = [k for k in f if k == "grid_mesh" or k.startswith("grid_mesh_")]
            for k in names:
                if f[k]["points"].shape == pts.shape and np.array_equal(f[k]["points"][...],
                                                                         pts):
                    return k
            name = f"grid_mesh_{len(names)}" if names else "grid_mesh"
            gm = f.create_group(name)
            gm["points"], gm["cells"] = pts, cells
        return name

    def adopt(self, old):
        """Continue the index of ``old`` (this run's writer before a rebuild on other
        ownership ranges; this one's block mesh is already in the file).  Collective."""
        self.steps = old.steps
        self.incomplete = old.incomplete

    # ------------------------------------------------------------ state
    def _set_complete(self):
        import h5py

        with h5py.File(self.h5name, "a") as f:
            f.attrs["complete"] = int(self.incomplete is None)
            f.attrs["status"] = "finished" if self.incomplete is None else self.incomplete

    def mark(self, status, reason=None):
        """As OutputWriter.mark, on every rank's file.  Collective."""
        self.incomplete = None if status == "finished" else f"{status}: {reason or ''}"
        self._set_complete()
        if self.rank == 0 and self.steps:
            self._write_index()
        self.sim.mpi.Barrier()

    def resume(self, step):
        """Keep the outputs before ``step`` in every piece.  Collective."""
        import h5py

        kept = keep_steps_before(self.h5name, step)
        with h5py.File(self.h5name, "r") as f:
            info = [(n, *_mesh_counts(f, f["grid"][f"{s:08d}"].attrs.get("mesh", "grid_mesh")))
                    for s, _, n in kept]
        info = self.sim.mpi.gather(info, root=0)
        if self.rank == 0:
            self.steps = [(s, t, [c[k] for c in info]) for k, (s, t, _) in enumerate(kept)]
        self.incomplete = "running"
        self._set_complete()
        self.sim.mpi.Barrier()

    # ------------------------------------------------------------ write
    def _grid_fields(self):
        """Mass and velocity on this rank's block of nodes (x fastest)."""
        sim = self.sim
        g = sim.map_to_grid()  # owned nodes, the bodies' fields summed
        asm = sim.assembly
        asm.exchange.fill_ghosts()
        la = asm.loc.getArray(readonly=True).reshape(-1, asm.dof)
        la = sim.field_layout.node_sum(la)
        del g
        gs, gz = sim.grid.ghost_start, sim.grid.ghost_size
        cube = la.reshape(*[int(v) for v in gz[::-1]], -1)  # slowest direction first
        block = cube[tuple(slice(self.start[d] - gs[d], self.end[d] - gs[d])
                           for d in reversed(range(sim.dim)))].reshape(-1, la.shape[1])
        m = block[:, 0].copy()
        with np.errstate(invalid="ignore", divide="ignore"):
            vel = np.where(m[:, None] > 0, block[:, 1:1 + sim.dim] / m[:, None], 0.0)
        return m, vel

    def write(self, step, time):
        """This rank's particles and grid block at this step; rank 0 the index.
        Collective (the counts for the index)."""
        import h5py

        sim = self.sim
        mass, vel = self._grid_fields()
        key = f"{step:08d}"
        with sim.particles.access("x", "id", *self.names) as views:
            order = np.argsort(views[1][:, 0], kind="stable")
            with h5py.File(self.h5name, "a") as f:
                gp = f.require_group("particles").create_group(key)
                gp.attrs["time"] = time
                gp["points"] = _pad3(views[0][order])
                gp["cells"] = np.arange(order.shape[0], dtype=np.int64)[:, None]
                gp["id"] = views[1][order, 0].astype(np.int64)
                for name, a in zip(self.names, views[2:], strict=True):
                    gp[name] = xdmf_array(np.asarray(a[order], dtype=float), sim.dim)
                gg = f.require_group("grid").create_group(key)
                gg.attrs["time"] = time
                gg.attrs["mesh"] = self.mesh
                gg["mass"], gg["velocity"] = mass, _pad3(vel)
                mesh = (self.mesh, *_mesh_counts(f, self.mesh))
        counts = sim.mpi.gather((int(order.shape[0]), *mesh), root=0)
        if self.rank == 0:
            self.steps.append((step, time, counts))
            self._write_index()
        sim.mpi.Barrier()

    # ------------------------------------------------------------ XDMF
    def _write_index(self):
        sim = self.sim
        dim = sim.dim
        pgrids, ggrids = [], []
        for step, time, counts in self.steps:
            key = f"{step:08d}"
            parts, blocks = [], []
            for k, (n, mesh, nn, nc) in enumerate(counts):
                h5 = os.path.basename(piece_name(self.stem, k))
                if n:
                    pre = f"{h5}:/particles/{key}"
                    attrs = [_attr(f"{pre}/id", "id", (n, 1), "Int"),
                             _attr(f"{pre}/points", "position", (n, 3))]
                    for name in self.names:
                        bs = sim.particles.fields[name][0]
                        bs = 1 if bs == 1 else 3 if bs == dim else 9 if bs == dim * dim else 0
                        if bs:
                            attrs.append(_attr(f"{pre}/{name}", name, (n, bs)))
                    parts.append(
                        f'<Grid Name="rank{k}" GridType="Uniform">'
                        f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" '
                        f'NodesPerElement="1">{_item(f"{pre}/cells", f"{n} 1", "Int")}'
                        f'</Topology><Geometry GeometryType="XYZ">'
                        f'{_item(f"{pre}/points", f"{n} 3")}</Geometry>{"".join(attrs)}'
                        "</Grid>")
                topo = grid_topology(dim, f"{h5}:/{mesh}/cells", nn, nc)
                geo = (f'<Geometry GeometryType="XYZ">'
                       f'{_item(f"{h5}:/{mesh}/points", f"{nn} 3")}</Geometry>')
                blocks.append(
                    f'<Grid Name="rank{k}" GridType="Uniform">{topo}{geo}'
                    + _attr(f"{h5}:/grid/{key}/mass", "mass", (nn, 1))
                    + _attr(f"{h5}:/grid/{key}/velocity", "velocity", (nn, 3)) + "</Grid>")
            pgrids.append(f'<Grid Name="particles_{key}" GridType="Collection" '
                          f'CollectionType="Spatial"><Time Value="{time!r}"/>'
                          + "".join(parts) + "</Grid>")
            ggrids.append(f'<Grid Name="grid_{key}" GridType="Collection" '
                          f'CollectionType="Spatial"><Time Value="{time!r}"/>'
                          + "".join(blocks) + "</Grid>")
        write_indexes(self.stem, self.incomplete, pgrids, ggrids)


def _mesh_counts(f, name):
    """(nodes, cells) of the block mesh group ``name`` of an open piece."""
    return int(f[name]["points"].shape[0]), int(f[name]["cells"].shape[0])


def _attr(path, name, shape, number="Float"):
    n, bs = shape
    kind = {1: "Scalar", 3: "Vector", 9: "Tensor"}[bs]
    dims = f"{n}" if bs == 1 else f"{n} {bs}"
    return (f'<Attribute Name="{name}" AttributeType="{kind}" Center="Node">'
            f"{_item(path, dims, number)}</Attribute>")
