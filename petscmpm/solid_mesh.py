"""A region of space from a volume mesh (``mesh:FILE`` in 3D): the union of its tetrahedra
and hexahedra (higher-order cells by their corner nodes), read with meshio.

A hexahedron (VTK order: the lower face 0-1-2-3, the upper 4-5-6-7) is split into the six
tetrahedra around its diagonal 0-6, exact for planar faces.  A point X is in tetrahedron
(a, b, c, d) when its barycentric coordinates lambda = T^-1 (X - a), T = [b - a, c - a,
d - a], and 1 - sum(lambda) are all >= -tol (tol 1e-12: the boundary belongs to the
region, as for the plane regions of petscmpm.geometry).  The query points are bucketed on
a uniform grid over the mesh's box, so each tetrahedron tests only the points near it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

HEX_TETS = ((0, 1, 2, 6), (0, 2, 3, 6), (0, 3, 7, 6), (0, 7, 4, 6), (0, 4, 5, 6), (0, 5, 1, 6))
BARY_TOL = 1e-12


class SolidMeshRegion:
    """The union of a mesh's 3D cells; ``contains``, ``area`` (the volume), ``describe``."""

    def __init__(self, points, tets, path=""):
        self.points = np.ascontiguousarray(points[:, :3], dtype=float)
        self.tets = np.ascontiguousarray(tets, dtype=np.int64).reshape(-1, 4)
        self.path = path
        used = self.points[np.unique(self.tets)]
        self.lo, self.hi = used.min(axis=0), used.max(axis=0)
        a = self.points[self.tets[:, 0]]
        T = np.stack([self.points[self.tets[:, k]] - a for k in (1, 2, 3)], axis=-1)
        det = np.linalg.det(T)
        if np.any(np.abs(det) <= 1e-14 * float(np.max(self.hi - self.lo)) ** 3):
            raise ValueError("degenerate (zero-volume) cell")
        self.origin = np.ascontiguousarray(a)
        self.inverse = np.ascontiguousarray(np.linalg.inv(T).reshape(-1, 9))
        self.volume = float(np.abs(det).sum() / 6.0)

    @staticmethod
    def cells_of(mesh):
        """Tetrahedra of a meshio mesh's 3D blocks (hexahedra split), or None if it has
        none."""
        out = []
        for block in mesh.cells:
            if block.type.startswith("tetra"):
                out.append(block.data[:, :4])
            elif block.type.startswith("hexahedron"):
                out.append(np.concatenate([block.data[:, list(t)] for t in HEX_TETS]))
        return np.concatenate(out) if out else None

    @property
    def tol(self):
        return 1e-12 * float(np.max(self.hi - self.lo))

    def area(self):  # the volume (the region's measure)
        return self.volume

    def contains(self, X):
        X = np.ascontiguousarray(X, dtype=float).reshape(-1, 3)
        out = np.zeros(X.shape[0], dtype=np.bool_)
        if X.shape[0] == 0:
            return out
        nb_ = max(1, int(round((self.tets.shape[0] / 6.0) ** (1.0 / 3.0))))
        shape = np.full(3, nb_, dtype=np.int64)
        size = np.maximum((self.hi - self.lo) / nb_, 1e-300)
        _contains(X, self.points, self.tets, self.origin, self.inverse, self.lo - self.tol,
                  size, shape, BARY_TOL, out)
        return out

    def describe(self):
        return f"mesh:{self.path}"


@nb.njit(cache=True)
def _contains(X, points, tets, origin, inverse, lo, size, shape, tol, out):
    """out[p] = X_p lies in some tetrahedron (module doc)."""
    n = X.shape[0]
    nbk = shape[0] * shape[1] * shape[2]
    bucket = np.full(n, -1, dtype=np.int64)
    count = np.zeros(nbk + 1, dtype=np.int64)
    ijk = np.empty(3, dtype=np.int64)
    for p in range(n):
        ok = True
        for d in range(3):
            c = int(np.floor((X[p, d] - lo[d]) / size[d]))
            if c == shape[d]:  # the upper face
                c = shape[d] - 1
            if c < 0 or c >= shape[d]:
                ok = False
            ijk[d] = c
        if ok:
            b = ijk[0] + shape[0] * (ijk[1] + shape[1] * ijk[2])
            bucket[p] = b
            count[b + 1] += 1
    for b in range(nbk):
        count[b + 1] += count[b]
    fill = count[:-1].copy()
    items = np.empty(count[nbk], dtype=np.int64)
    for p in range(n):
        if bucket[p] >= 0:
            items[fill[bucket[p]]] = p
            fill[bucket[p]] += 1
    r0 = np.empty(3, dtype=np.int64)
    r1 = np.empty(3, dtype=np.int64)
    for t in range(tets.shape[0]):
        for d in range(3):
            a = 1e300
            z = -1e300
            for k in range(4):
                v = points[tets[t, k], d]
                a = min(a, v)
                z = max(z, v)
            r0[d] = max(0, min(shape[d] - 1, int(np.floor((a - lo[d]) / size[d]))))
            r1[d] = max(0, min(shape[d] - 1, int(np.floor((z - lo[d]) / size[d]))))
        for k in range(r0[2], r1[2] + 1):
            for j in range(r0[1], r1[1] + 1):
                for i in range(r0[0], r1[0] + 1):
                    b = i + shape[0] * (j + shape[1] * k)
                    for q in range(count[b], count[b + 1]):
                        p = items[q]
                        if out[p]:
                            continue
                        d0 = X[p, 0] - origin[t, 0]
                        d1 = X[p, 1] - origin[t, 1]
                        d2 = X[p, 2] - origin[t, 2]
                        s = 0.0
                        inside = True
                        for m in range(3):
                            lam = inverse[t, 3 * m] * d0 + inverse[t, 3 * m + 1] * d1 \
                                + inverse[t, 3 * m + 2] * d2
                            s += lam
                            if lam < -tol:
                                inside = False
                        if inside and s <= 1.0 + tol:
                            out[p] = True
