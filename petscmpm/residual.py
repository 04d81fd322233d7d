"""The one residual assembly shared by every stepper: R = f_ext + f_int - M a.

``assemble`` maps mass, mass-weighted particle vectors and forces to the grid (P2G into the
ghosted local Vec, then the ghost sums into the owned nodes, petscmpm.ghosts); ``residual`` forms
R_i = f^ext_i + f^int_i - m_i a_i on the owned nodes (seed eq. 9, lumped mass).  The
explicit steppers solve R(a) = 0 for a; an implicit stepper evaluates the same function
with trial stresses and its own accelerations.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from petscmpm import fused, transfer
from petscmpm.ghosts import GhostExchange


class ShapeCache:
    """Per-step node ids, weights and gradients of every local particle (grown on demand)."""

    def __init__(self, nn, dim):
        self.nn, self.dim = nn, dim
        self._cap = 0
        self.n = 0
        self._alloc(1024)

    def _alloc(self, cap):
        self._cap = cap
        self._idx = np.zeros((cap, self.nn), dtype=np.int64)
        self._w = np.zeros((cap, self.nn))
        self._gw = np.zeros((cap, self.nn, self.dim))

    def resize(self, n):
        if n > self._cap:
            self._alloc(int(n * 1.25) + 16)
        self.n = n
        self.idx = self._idx[:n]
        self.w = self._w[:n]
        self.gw = self._gw[:n]


class ResidualAssembly:
    """P2G into a DMDA of dof 1 + (nvec + 2) dim and the residual on owned nodes.

    Layout of a node: [m, m vec_1 .. m vec_nvec, f_int, f_ext]; vec_1 is the velocity.
    With ``fields`` B > 1 (contact between bodies, petscmpm.multifield) every node has B
    such rows, row i B + b for field b, and the shape cache holds the expanded rows.
    """

    def __init__(self, grid, gravity, vectors=("v",), hoop=False, fields=1):
        self.grid = grid
        self.dim = dim = grid.dim
        self.vectors = tuple(vectors)
        nvec = len(self.vectors)
        self.dof = 1 + (nvec + 2) * dim
        self.o_fint = 1 + nvec * dim
        self.o_fext = self.o_fint + dim
        self.fields = int(fields)
        self.da = grid.dm_with_dof(self.dof * self.fields)
        self.gravity = np.asarray(gravity, dtype=float)
        self.jmax = 1.0  # this rank's largest det F_p of the last P2G (at least 1)
        self.loc = self.da.createLocalVec()
        self.glob = self.da.createGlobalVec()
        # one rank: the ghosted local layout is the global one (no ghost nodes), so P2G
        # accumulates straight into the global vector (no zeroing and copy of a second one)
        self.serial = self.loc.getSize() == self.glob.getSize() and grid.comm.getSize() == 1
        # several ranks: the owned values stay in place where the layout allows it
        self.exchange = GhostExchange(self.da, self.loc, self.glob)
        self.no_body = np.zeros((0, dim))
        self.no_affine = np.zeros((0, dim * dim))
        self.hoop = hoop  # axisymmetric: the hoop stress and stretch (petscmpm.axisymmetry)
        self.no_hoop = np.zeros((0, 1))
        self._vecs = np.zeros((0, nvec * dim))
        self.nodal_load = None  # (owned nodes, dim) external nodal forces (surface loads)

    def _gather_vectors(self, particles, views):
        """(n, nvec*dim) particle vectors; the velocity view itself when it is the only one."""
        if len(self.vectors) == 1:
            return views[self.vectors[0]]
        n = particles.local_size
        if self._vecs.shape[0] < n:
            self._vecs = np.zeros((int(n * 1.25) + 16, len(self.vectors) * self.dim))
        vecs = self._vecs[:n]
        for k, name in enumerate(self.vectors):
            vecs[:, k * self.dim:(k + 1) * self.dim] = views[name]
        return vecs

    def assemble(self, particles, cache, stress=None, mode=transfer.MASS_MOMENTUM |
                 transfer.FORCES, affine=None, affine_kind=transfer.AFFINE_GIVEN,
                 velocity=None, F=None):
        """Owned grid array (nodes, dof) of this P2G.  Collective.

        ``stress`` replaces the committed stress (trial stresses), ``affine`` (n, dim*dim)
        adds an affine part of kind ``affine_kind`` to the projected velocity (see
        ``transfer.p2g``), ``velocity`` replaces v_p, ``F`` the deformation gradient that
        sets the volumes V_p = det(F_p) V_p^0 (the total-Lagrangian frame passes I).
        """
        la = self._begin()
        names = ["x", "mass", "vol0", "F", "stress", *self.vectors]
        if particles.has("body_force"):
            names.append("body_force")
        if self.hoop:
            names += ["r0", "stress_zz"]
        with particles.access(*names) as views:
            fv = dict(zip(names, views, strict=True))
            if velocity is not None:
                fv["v"] = velocity
            if F is not None:
                fv["F"] = F
            vecs = self._gather_vectors(particles, fv)
            g = self.grid
            stray, self.jmax = transfer.p2g(cache.idx, cache.w, cache.gw, fv["mass"], vecs,
                                 self.no_affine if affine is None else affine,
                                 transfer.AFFINE_NONE if affine is None else affine_kind,
                                 fv["x"], g.local_nodes, g.h, fv["vol0"],
                                 fv["F"], fv["stress"] if stress is None else stress,
                                 fv.get("body_force", self.no_body), self.gravity,
                                 fv.get("r0", self.no_hoop), fv.get("stress_zz", self.no_hoop),
                                 mode, la)
        return self._finish(particles, stray, mode, "body_force" in fv)

    def assemble_fused(self, particles, kernel, param, affine=None,
                       affine_kind=transfer.AFFINE_GIVEN):
        """``assemble`` (both blocks, the committed stress) with the fused P2G ``kernel`` of
        a tensor-product shape (petscmpm.fused), which evaluates the weights itself.
        Collective."""
        if self.dim == 1 or self.dof != 1 + 3 * self.dim:  # [m, m v, f_int, f_ext]
            raise ValueError(f"assemble_fused: a 2D or 3D layout of 1 + 3 dim values a node "
                             f"is needed, this assembly has {self.dof} in {self.dim}D")
        la = self._begin()
        names = ["x", "mass", "v", "vol0", "F", "stress"]
        if particles.has("body_force"):
            names.append("body_force")
        with particles.access(*names) as views:
            fv = dict(zip(names, views, strict=True))
            g = self.grid
            fv = {k: fused.flat(a) for k, a in fv.items()}
            stray, self.jmax = kernel(fv["x"], g.lo, g.h, g.ncells_array, g.ghost_start,
                                      g.ghost_size,
                           param, fv["mass"], fv["v"],
                           None if affine is None else fused.flat(affine),
                           transfer.AFFINE_NONE if affine is None else affine_kind,
                           fv["vol0"], fv["F"], fv["stress"],
                           fv.get("body_force", fused.flat(self.no_body)), self.gravity,
                           fused.flat(la))
        return self._finish(particles, stray, transfer.MASS_MOMENTUM | transfer.FORCES,
                            "body_force" in fv)

    def _begin(self):
        """The zeroed ghosted local array a P2G accumulates into."""
        target = self.glob if self.serial else self.loc
        target.zeroEntries()
        return target.getArray().reshape(-1, self.dof)

    def _finish(self, particles, stray, mode, has_body):
        """Check for a stray particle, sum the ghosted contributions into the owned nodes,
        form f_ext = m_i g without body forces (the P2G kernels then leave it: the same sum
        sum_p w_ip m_p g with two fewer values a node and particle) and add the nodal
        loads; the owned array."""
        stray_id = particles.flagged_id(stray)
        if stray_id >= 0:
            raise RuntimeError(f"P2G: particle id {stray_id} reaches nodes outside its rank's "
                               "ghosted grid (it was not migrated to the rank owning its cell)")
        if not self.serial:
            self.exchange.add_ghosts()
        o = self.o_fext
        if mode & transfer.FORCES and mode & transfer.MASS_MOMENTUM and not has_body:
            ga = self.glob.getArray().reshape(-1, self.dof)
            np.multiply(ga[:, 0:1], self.gravity, out=ga[:, o:o + self.dim])
        if self.nodal_load is not None and mode & transfer.FORCES:
            ga = self.glob.getArray().reshape(-1, self.dof)
            if self.fields == 1:
                ga[:, o:o + self.dim] += self.nodal_load
            else:  # a load's share for each body follows its mass at the node
                split_load(ga, self.nodal_load, self.fields, o)
        return self.glob.getArray(readonly=True).reshape(-1, self.dof)

    def writable(self):
        """The owned array of the last ``assemble``, writable (a projection replacing the
        momentum)."""
        return self.glob.getArray().reshape(-1, self.dof)

    def residual(self, g, accel, out):
        """R = f_ext + f_int - m a on owned nodes; ``accel`` (nodes, dim) or None for a = 0."""
        _residual(g, np.zeros((0, self.dim)) if accel is None else accel, self.o_fint,
                  self.dim, out)
        return out


@nb.njit(cache=True)
def _residual(g, accel, o_fint, dim, out):
    has_a = accel.shape[0] == g.shape[0]
    for i in range(g.shape[0]):
        for a in range(dim):
            r = g[i, o_fint + a] + g[i, o_fint + dim + a]
            if has_a:
                r -= g[i, 0] * accel[i, a]
            out[i, a] = r


@nb.njit(cache=True)
def split_load(g, load, B, o):
    """Add the nodal load of node i to its B field rows in proportion to their masses."""
    dim = load.shape[1]
    for i in range(load.shape[0]):
        m = 0.0
        for b in range(B):
            m += g[i * B + b, 0]
        for b in range(B):
            share = g[i * B + b, 0] / m if m > 0.0 else (1.0 if b == 0 else 0.0)
            for a in range(dim):
                g[i * B + b, o + a] += share * load[i, a]
