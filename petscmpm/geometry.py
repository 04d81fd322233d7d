"""Regions of space, the plane or the line given as text: bodies, excavations, boundary
regions.

    box:x0,x1                    (1D)     box:x0,y0,x1,y1      (2D, x0 < x1, y0 < y1)
    box:x0,y0,z0,x1,y1,z1        (3D)
    polygon:x1,y1,x2,y2,...      closed, simple (no self-intersection), at least 3 vertices
    disk:cx,cy,r                 annulus:cx,cy,r0,r1
    mesh:FILE                    the 2D cells (triangles, quads) of any file meshio reads;
                                 in 3D its tetrahedra and hexahedra (petscmpm.solid_mesh)
    cylinder:cx,cy,z0,z1,r       (3D) the upright cylinder of radius r about (cx, cy)
    sphere:cx,cy,cz,r            (3D)

Every region answers ``contains(X)`` for an (n, dim) array with a boolean per point.  The
boundary belongs to the region (a lattice point on an edge is inside), decided with a
tolerance of 1e-12 of the region's size so that a polygon and a triangulation of it agree
on every point.  A bad specification is a one-line :class:`UserError` naming the option.
"""

from __future__ import annotations

import math
import os

import numba as nb
import numpy as np

from petscmpm.errors import UserError

KINDS = ("box", "polygon", "disk", "annulus", "mesh", "cylinder", "sphere")
KINDS_3D = ("box", "cylinder", "sphere", "mesh")
REL_TOL = 1e-12  # boundary tolerance relative to the region's diameter (see module doc)


def _bad(option, spec, why):
    return UserError(f"option -{option}: value {spec!r} is not allowed; {why}")


def _numbers(option, spec, text):
    try:
        vals = [float(s) for s in text.replace(" ", "").split(",") if s != ""]
    except ValueError:
        raise _bad(option, spec, "give comma-separated real numbers after the kind") from None
    if not all(math.isfinite(v) for v in vals):
        raise _bad(option, spec, "the numbers must be finite")
    return np.array(vals)


def parse(spec, dim, option, base_dir=""):
    """The region of ``spec`` (see module doc); ``base_dir`` resolves relative mesh paths."""
    kind, sep, rest = str(spec).partition(":")
    if not sep or kind not in KINDS:
        raise _bad(option, spec, "give KIND:VALUES with KIND one of " + "|".join(KINDS))
    if dim == 3 and kind not in KINDS_3D:
        raise _bad(option, spec, f"a {kind} is plane: 3D regions are "
                   + "|".join(KINDS_3D))
    if kind in ("cylinder", "sphere") and dim != 3:
        raise _bad(option, spec, f"a {kind} needs -mpm_dim 3")
    if kind == "mesh":
        if dim == 1:
            raise _bad(option, spec, "a mesh region needs -mpm_dim 2 or 3")
        path = rest if os.path.isabs(rest) or not base_dir else os.path.join(base_dir, rest)
        return MeshRegion.read(path, option, spec, dim)
    v = _numbers(option, spec, rest)
    if kind == "box":
        if v.size != 2 * dim:
            raise _bad(option, spec, f"a box in {dim}D has {2 * dim} numbers: "
                       + ("x0,x1", "x0,y0,x1,y1", "x0,y0,z0,x1,y1,z1")[dim - 1])
        lo, hi = v[:dim], v[dim:]
        if np.any(hi <= lo):
            raise _bad(option, spec, "a box needs x0 < x1"
                       + ("", " and y0 < y1", ", y0 < y1 and z0 < z1")[dim - 1])
        return Box(lo, hi)
    if kind == "cylinder":
        if v.size != 5 or v[4] <= 0 or v[3] <= v[2]:
            raise _bad(option, spec, "a cylinder is cx,cy,z0,z1,r with z0 < z1 and r > 0")
        return Cylinder(v[:2], v[2], v[3], v[4])
    if kind == "sphere":
        if v.size != 4 or v[3] <= 0:
            raise _bad(option, spec, "a sphere is cx,cy,cz,r with r > 0")
        return Sphere(v[:3], v[3])
    if dim != 2:
        raise _bad(option, spec, f"a {kind} needs -mpm_dim 2 (1D regions are boxes)")
    if kind == "disk":
        if v.size != 3 or v[2] <= 0:
            raise _bad(option, spec, "a disk is cx,cy,r with r > 0")
        return Annulus(v[:2], 0.0, v[2])
    if kind == "annulus":
        if v.size != 4 or not 0 <= v[2] < v[3]:
            raise _bad(option, spec, "an annulus is cx,cy,r0,r1 with 0 <= r0 < r1")
        return Annulus(v[:2], v[2], v[3])
    if v.size % 2 or v.size < 6:
        raise _bad(option, spec, "a polygon needs at least 3 vertices x,y (an even count "
                   "of numbers)")
    return Polygon(v.reshape(-1, 2), option, spec)


class Region:
    """Base: a region knows its bounding box and which points it contains."""

    lo: np.ndarray
    hi: np.ndarray

    @property
    def tol(self):
        return REL_TOL * max(float(np.max(self.hi - self.lo)), 1e-300)

    def contains(self, X):
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError


class Box(Region):
    def __init__(self, lo, hi):
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)

    def contains(self, X):
        X = np.asarray(X, float)
        t = self.tol
        return np.all((X >= self.lo - t) & (X <= self.hi + t), axis=1)

    def area(self):
        return float(np.prod(self.hi - self.lo))

    def describe(self):
        return "box:" + ",".join(f"{c:g}" for c in (*self.lo, *self.hi))


class Annulus(Region):
    """r0 <= |x - c| <= r1 (a disk when r0 = 0)."""

    def __init__(self, centre, r0, r1):
        self.c, self.r0, self.r1 = np.asarray(centre, float), float(r0), float(r1)
        self.lo, self.hi = self.c - r1, self.c + r1

    def contains(self, X):
        r = np.hypot(*(np.asarray(X, float) - self.c).T)
        t = self.tol
        return (r <= self.r1 + t) & (r >= self.r0 - t if self.r0 > 0 else True)

    def area(self):
        return math.pi * (self.r1**2 - self.r0**2)

    def describe(self):
        if self.r0 == 0:
            return f"disk:{self.c[0]:g},{self.c[1]:g},{self.r1:g}"
        return f"annulus:{self.c[0]:g},{self.c[1]:g},{self.r0:g},{self.r1:g}"


class Cylinder(Region):
    """|(x, y) - c| <= r and z0 <= z <= z1: an upright circular cylinder (3D)."""

    def __init__(self, centre, z0, z1, r):
        self.c, self.z0, self.z1, self.r = np.asarray(centre, float), float(z0), float(z1), \
            float(r)
        self.lo = np.array([self.c[0] - r, self.c[1] - r, z0])
        self.hi = np.array([self.c[0] + r, self.c[1] + r, z1])

    def contains(self, X):
        X = np.asarray(X, float)
        t = self.tol
        r = np.hypot(X[:, 0] - self.c[0], X[:, 1] - self.c[1])
        return (r <= self.r + t) & (X[:, 2] >= self.z0 - t) & (X[:, 2] <= self.z1 + t)

    def area(self):  # the volume (the region's measure)
        return math.pi * self.r**2 * (self.z1 - self.z0)

    def describe(self):
        return (f"cylinder:{self.c[0]:g},{self.c[1]:g},{self.z0:g},{self.z1:g},"
                f"{self.r:g}")


class Sphere(Region):
    """|x - c| <= r (3D)."""

    def __init__(self, centre, r):
        self.c, self.r = np.asarray(centre, float), float(r)
        self.lo, self.hi = self.c - r, self.c + r

    def contains(self, X):
        d = np.asarray(X, float) - self.c
        return np.sqrt(np.einsum("pd,pd->p", d, d)) <= self.r + self.tol

    def area(self):  # the volume (the region's measure)
        return 4.0 / 3.0 * math.pi * self.r**3

    def describe(self):
        return f"sphere:{self.c[0]:g},{self.c[1]:g},{self.c[2]:g},{self.r:g}"


class Polygon(Region):
    """A simple closed polygon (the last vertex joins the first; a repeated first vertex
    at the end is dropped)."""

    def __init__(self, vertices, option="", spec=""):
        P = np.asarray(vertices, float)
        if P.shape[0] > 3 and np.all(P[0] == P[-1]):
            P = P[:-1]
        self.P = P
        self.lo, self.hi = P.min(axis=0), P.max(axis=0)
        seg = np.roll(P, -1, axis=0) - P
        if np.any(np.hypot(*seg.T) <= self.tol):
            raise _bad(option, spec, "the polygon has a repeated vertex (a zero-length edge)")
        k = _first_crossing(P, self.tol)
        if k >= 0:
            raise _bad(option, spec, f"the polygon crosses itself (edge {k + 1} meets a "
                       "non-adjacent edge); give the vertices of a simple polygon in order")
        if abs(self.area()) <= REL_TOL * float(np.max(self.hi - self.lo)) ** 2:
            raise _bad(option, spec, "the polygon is degenerate (zero area)")

    def signed_area(self):
        x, y = self.P[:, 0], self.P[:, 1]  # shoelace formula
        return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    def area(self):
        return abs(self.signed_area())

    def contains(self, X):
        X = np.ascontiguousarray(X, dtype=float)
        out = np.zeros(X.shape[0], dtype=np.bool_)
        _in_polygon(X, self.P, self.tol, out)
        return out

    def describe(self):
        return "polygon:" + ",".join(f"{c:g}" for c in self.P.reshape(-1))


class MeshRegion(Region):
    """The union of a mesh's 2D cells: triangles and quadrilaterals (higher-order cells by
    their corner nodes), read with meshio."""

    def __init__(self, points, triangles, quads, path=""):
        self.points = np.ascontiguousarray(points[:, :2], dtype=float)
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)
        self.quads = np.ascontiguousarray(quads, dtype=np.int64).reshape(-1, 4)
        self.path = path
        used = np.concatenate([self.triangles.reshape(-1), self.quads.reshape(-1)])
        self.lo = self.points[used].min(axis=0)
        self.hi = self.points[used].max(axis=0)
        # every cell as a convex-or-not polygon of 4 corners (a triangle repeats its last)
        tri4 = np.concatenate([self.triangles, self.triangles[:, 2:3]], axis=1)
        self.cells = np.concatenate([tri4, self.quads]).astype(np.int64)
        self._buckets = _Buckets(self.points, self.cells, self.lo, self.hi)

    @classmethod
    def read(cls, path, option, spec, dim=2):
        """The region of mesh file ``path``: its 2D cells, or in 3D its tetrahedra and
        hexahedra (petscmpm.solid_mesh)."""
        if not os.path.isfile(path):
            raise _bad(option, spec, f"mesh file {path!r} does not exist")
        import contextlib
        import io

        import meshio

        said = io.StringIO()
        try:  # meshio prints some of its complaints and may even exit: keep both here
            with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
                mesh = meshio.read(path)
        except (Exception, SystemExit) as exc:
            text = (str(exc) if not isinstance(exc, SystemExit) else "") or said.getvalue()
            first = (text.strip().splitlines() or [type(exc).__name__])[0]
            raise _bad(option, spec, f"meshio cannot read {path!r}: {first}") from None
        if dim == 3:
            from petscmpm.solid_mesh import SolidMeshRegion

            tets = SolidMeshRegion.cells_of(mesh)
            if tets is None:
                kinds = ",".join(sorted({b.type for b in mesh.cells})) or "none"
                raise _bad(option, spec, f"mesh file {path!r} has no 3D cells (tetrahedra or "
                           f"hexahedra); its cells: {kinds}")
            try:
                return SolidMeshRegion(np.asarray(mesh.points, dtype=float), tets, path)
            except ValueError as err:
                raise _bad(option, spec, f"mesh file {path!r} has a {err}") from None
        tris, quads = [], []
        for block in mesh.cells:
            if block.type.startswith("triangle"):
                tris.append(block.data[:, :3])
            elif block.type.startswith("quad"):
                quads.append(block.data[:, :4])
        if not tris and not quads:
            kinds = ",".join(sorted({b.type for b in mesh.cells})) or "none"
            raise _bad(option, spec, f"mesh file {path!r} has no 2D cells (triangles or "
                       f"quads); its cells: {kinds}")
        pts = np.asarray(mesh.points, dtype=float)
        if pts.shape[1] > 2 and np.any(np.abs(pts[:, 2]) > 1e-12 * max(np.ptp(pts[:, :2]), 1)):
            raise _bad(option, spec, f"mesh file {path!r} is not planar (z != 0)")
        return cls(pts, np.concatenate(tris) if tris else np.zeros((0, 3), np.int64),
                   np.concatenate(quads) if quads else np.zeros((0, 4), np.int64), path)

    def area(self):
        return float(np.sum(np.abs(_cell_areas(self.points, self.cells))))

    def contains(self, X):
        X = np.ascontiguousarray(X, dtype=float)
        out = np.zeros(X.shape[0], dtype=np.bool_)
        b = self._buckets
        _in_cells(X, self.points, self.cells, b.lo, b.size, b.shape, b.start, b.items,
                  self.tol, out)
        return out

    def quadrature_points(self, k):
        """k x k points per quad at the centres of the sub-squares of its bilinear map and
        k^2 per triangle at the centroids of its uniform subdivision; their volumes share
        out each cell's area exactly (det J of a bilinear map is linear in the reference
        coordinates, so the midpoint rule integrates it exactly)."""
        tri_x, tri_v = _triangle_points(self.points, self.triangles, k)
        quad_x, quad_v = _quad_points(self.points, self.quads, k)
        return np.concatenate([tri_x, quad_x]), np.concatenate([tri_v, quad_v])

    def describe(self):
        return f"mesh:{self.path}"


class _Buckets:
    """Cells binned on a uniform grid of their bounding boxes (CSR: start, items)."""

    def __init__(self, points, cells, lo, hi):
        nc = max(cells.shape[0], 1)
        ext = np.maximum(hi - lo, 1e-300)
        nb_ = max(1, int(math.sqrt(nc)))
        self.shape = np.array([nb_, nb_], dtype=np.int64)
        self.size = ext / nb_ * (1 + 1e-9)
        self.lo = lo.astype(float)
        self.start, self.items = _bin_cells(points, cells, self.lo, self.size, self.shape)


# ------------------------------------------------------------------------------ kernels
@nb.njit(cache=True, inline="always")
def _on_segment(px, py, ax, ay, bx, by, tol):
    """Is (px, py) within ``tol`` of the segment a-b?"""
    dx, dy = bx - ax, by - ay
    L2 = dx * dx + dy * dy
    t = ((px - ax) * dx + (py - ay) * dy) / L2
    t = min(1.0, max(0.0, t))
    ex, ey = ax + t * dx - px, ay + t * dy - py
    return ex * ex + ey * ey <= tol * tol


@nb.njit(cache=True, inline="always")
def _in_ring(px, py, P, i0, nv, idx, tol):
    """Point in the closed polygon of vertices P[idx[i0 + k]] (k < nv), boundary included
    (crossing number; the boundary test first)."""
    inside = False
    for k in range(nv):
        a = idx[i0 + k] if idx.shape[0] else i0 + k
        b = idx[i0 + (k + 1) % nv] if idx.shape[0] else i0 + (k + 1) % nv
        ax, ay, bx, by = P[a, 0], P[a, 1], P[b, 0], P[b, 1]
        if _on_segment(px, py, ax, ay, bx, by, tol):
            return True
        if (ay > py) != (by > py):
            xc = ax + (py - ay) * (bx - ax) / (by - ay)
            if px < xc:
                inside = not inside
    return inside


@nb.njit(cache=True)
def _in_polygon(X, P, tol, out):
    none = np.zeros(0, dtype=np.int64)
    for p in range(X.shape[0]):
        out[p] = _in_ring(X[p, 0], X[p, 1], P, 0, P.shape[0], none, tol)


@nb.njit(cache=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@nb.njit(cache=True)
def _first_crossing(P, tol):
    """First edge k that meets a non-adjacent edge (touching counts), or -1.  O(n^2)."""
    n = P.shape[0]
    for i in range(n):
        ax, ay = P[i, 0], P[i, 1]
        bx, by = P[(i + 1) % n, 0], P[(i + 1) % n, 1]
        for j in range(i + 1, n):
            if j == i or (j + 1) % n == i or (i + 1) % n == j:
                continue  # adjacent edges share a vertex
            cx, cy = P[j, 0], P[j, 1]
            dx, dy = P[(j + 1) % n, 0], P[(j + 1) % n, 1]
            d1 = _orient(cx, cy, dx, dy, ax, ay)
            d2 = _orient(cx, cy, dx, dy, bx, by)
            d3 = _orient(ax, ay, bx, by, cx, cy)
            d4 = _orient(ax, ay, bx, by, dx, dy)
            if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 != 0 and d2 != 0 \
                    and d3 != 0 and d4 != 0:
                return i
            if (_on_segment(ax, ay, cx, cy, dx, dy, tol) or _on_segment(bx, by, cx, cy, dx, dy, tol)
                    or _on_segment(cx, cy, ax, ay, bx, by, tol)
                    or _on_segment(dx, dy, ax, ay, bx, by, tol)):
                return i
    return -1


@nb.njit(cache=True)
def _bin_cells(points, cells, lo, size, shape):
    nc = cells.shape[0]
    nbk = shape[0] * shape[1]
    count = np.zeros(nbk + 1, dtype=np.int64)
    rng = np.zeros((nc, 4), dtype=np.int64)
    for c in range(nc):
        x0, y0, x1, y1 = 1e300, 1e300, -1e300, -1e300
        for k in range(4):
            q = cells[c, k]
            x0, x1 = min(x0, points[q, 0]), max(x1, points[q, 0])
            y0, y1 = min(y0, points[q, 1]), max(y1, points[q, 1])
        i0 = max(0, min(shape[0] - 1, int((x0 - lo[0]) / size[0])))
        i1 = max(0, min(shape[0] - 1, int((x1 - lo[0]) / size[0])))
        j0 = max(0, min(shape[1] - 1, int((y0 - lo[1]) / size[1])))
        j1 = max(0, min(shape[1] - 1, int((y1 - lo[1]) / size[1])))
        rng[c, 0], rng[c, 1], rng[c, 2], rng[c, 3] = i0, i1, j0, j1
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                count[j * shape[0] + i + 1] += 1
    for b in range(nbk):
        count[b + 1] += count[b]
    items = np.empty(count[nbk], dtype=np.int64)
    fill = count[:-1].copy()
    for c in range(nc):
        for j in range(rng[c, 2], rng[c, 3] + 1):
            for i in range(rng[c, 0], rng[c, 1] + 1):
                b = j * shape[0] + i
                items[fill[b]] = c
                fill[b] += 1
    return count, items


@nb.njit(cache=True)
def _in_cells(X, points, cells, lo, size, shape, start, items, tol, out):
    """Point in any cell (boundary included), testing the cells binned near the point.
    A point within ``tol`` of a bucket edge is looked up in the neighbouring buckets too."""
    for p in range(X.shape[0]):
        px, py = X[p, 0], X[p, 1]
        out[p] = False
        fi = (px - lo[0]) / size[0]
        fj = (py - lo[1]) / size[1]
        ti, tj = tol / size[0], tol / size[1]
        i0, i1 = int(math.floor(fi - ti)), int(math.floor(fi + ti))
        j0, j1 = int(math.floor(fj - tj)), int(math.floor(fj + tj))
        for j in range(max(j0, 0), min(j1, shape[1] - 1) + 1):
            for i in range(max(i0, 0), min(i1, shape[0] - 1) + 1):
                b = j * shape[0] + i
                for q in range(start[b], start[b + 1]):
                    c = items[q]
                    nv = 3 if cells[c, 3] == cells[c, 2] else 4
                    if _in_ring(px, py, points, c * 4, nv, cells.reshape(-1), tol):
                        out[p] = True
                        break
                if out[p]:
                    break
            if out[p]:
                break


@nb.njit(cache=True)
def _cell_areas(points, cells):
    out = np.empty(cells.shape[0])
    for c in range(cells.shape[0]):
        nv = 3 if cells[c, 3] == cells[c, 2] else 4
        s = 0.0
        for k in range(nv):
            a, b = cells[c, k], cells[c, (k + 1) % nv]
            s += points[a, 0] * points[b, 1] - points[b, 0] * points[a, 1]
        out[c] = 0.5 * s
    return out


def _triangle_points(P, tris, k):
    """Centroids and areas of the k^2 triangles of each triangle's uniform subdivision."""
    if tris.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros(0)
    bary = []  # barycentric (l1, l2) of the sub-triangle centroids, on a k-lattice
    for i in range(k):
        for j in range(k - i):
            bary.append(((i + 1 / 3) / k, (j + 1 / 3) / k))          # upright
            if i + j < k - 1:
                bary.append(((i + 2 / 3) / k, (j + 2 / 3) / k))      # inverted
    B = np.array(bary)
    A, Bv, C = P[tris[:, 0]], P[tris[:, 1]], P[tris[:, 2]]
    X = (A[:, None, :] + B[None, :, 0:1] * (Bv - A)[:, None, :]
         + B[None, :, 1:2] * (C - A)[:, None, :])
    area = 0.5 * np.abs((Bv[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1])
                        - (Bv[:, 1] - A[:, 1]) * (C[:, 0] - A[:, 0]))
    vol = np.repeat(area / k**2, B.shape[0])
    return X.reshape(-1, 2), vol


def _quad_points(P, quads, k):
    """Midpoints of k x k sub-squares of each quad's bilinear map, with |det J| / k^2."""
    if quads.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros(0)
    s = (np.arange(k) + 0.5) / k
    xi, eta = (a.reshape(-1) for a in np.meshgrid(s, s, indexing="xy"))
    N = np.stack([(1 - xi) * (1 - eta), xi * (1 - eta), xi * eta, (1 - xi) * eta], axis=1)
    dNx = np.stack([-(1 - eta), 1 - eta, eta, -eta], axis=1)
    dNe = np.stack([-(1 - xi), -xi, xi, 1 - xi], axis=1)
    C = P[quads]  # (nq, 4, 2)
    X = np.einsum("qk,ckd->cqd", N, C)
    Jx = np.einsum("qk,ckd->cqd", dNx, C)
    Je = np.einsum("qk,ckd->cqd", dNe, C)
    det = np.abs(Jx[..., 0] * Je[..., 1] - Jx[..., 1] * Je[..., 0]) / k**2
    return X.reshape(-1, 2), det.reshape(-1)
