"""Tensor-product shape functions on the uniform grid, built from a 1D weight kernel.

A 1D kernel ``w1d(xr, ncell, param, w, dw) -> base`` receives the particle position in
cell units ``xr = (x - lo)/h``, fills the weights ``w[k]`` and their derivatives ``dw[k]``
(per cell unit) of nodes ``base + k`` and returns ``base``.  :func:`tensor_evaluate` turns
it into the per-particle node indices, weights and gradients of each of its ``npd**dim``
nodes; each shape module wraps it in a module-level kernel (``evaluator``).
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def reflect(base, ncell, w, dw):
    """Boundary treatment by linear extrapolation: the function of the node beyond a face,
    x_-1 = 2 x_0 - x_1, is split as 2 N_-1 onto node 0 and -N_-1 onto node 1 (likewise at
    the upper face).  Keeps partition of unity and linear reproduction up to the face."""
    npd = w.shape[0]
    for a in range(npd):
        i = base + a
        if i == -1 and a + 2 < npd:
            w[a + 1] += 2.0 * w[a]
            w[a + 2] -= w[a]
            dw[a + 1] += 2.0 * dw[a]
            dw[a + 2] -= dw[a]
            w[a] = 0.0
            dw[a] = 0.0
        elif i == ncell + 1 and a >= 2:
            w[a - 1] += 2.0 * w[a]
            w[a - 2] -= w[a]
            dw[a - 1] += 2.0 * dw[a]
            dw[a - 2] -= dw[a]
            w[a] = 0.0
            dw[a] = 0.0


@nb.njit(inline="always")
def tensor_evaluate(w1d, npd, fold, x, lo, h, ncell, gstart, gsize, param, idx, w, gw):
    """Fill, for every particle, the flat ghosted-local index, weight and gradient of each
    of its ``npd**dim`` nodes from the 1D kernel ``w1d`` (a jitted function: each shape
    module wraps this in its own module-level kernel, which numba caches once; a closure
    built per process would be compiled again in every run).

    ``param`` is (1, dim) for a parameter shared by all particles, or (n, dim) per particle.
    With ``fold`` the function of a node just beyond a face is extrapolated onto the two
    nearest nodes (see :func:`reflect`); otherwise nodes beyond the grid get no weight.
    """
    n, dim = x.shape
    inv_h = 1.0 / h
    wk = np.empty((dim, npd))
    dwk = np.empty((dim, npd))
    base = np.empty(dim, dtype=np.int64)
    shared = param.shape[0] != n or n == 1
    for p in range(n):
        row = 0 if shared else p
        for d in range(dim):
            base[d] = w1d((x[p, d] - lo[d]) * inv_h, ncell[d], param[row, d], wk[d], dwk[d])
            if fold:
                reflect(base[d], ncell[d], wk[d], dwk[d])
        if dim == 1:
            for a in range(npd):
                i = base[0] + a
                if 0 <= i <= ncell[0]:
                    idx[p, a] = i - gstart[0]
                    w[p, a] = wk[0, a]
                    gw[p, a, 0] = dwk[0, a] * inv_h
                else:
                    idx[p, a] = 0
                    w[p, a] = 0.0
                    gw[p, a, 0] = 0.0
        elif dim == 2:
            k = 0
            for b in range(npd):
                j = base[1] + b
                for a in range(npd):
                    i = base[0] + a
                    if 0 <= i <= ncell[0] and 0 <= j <= ncell[1]:
                        idx[p, k] = (i - gstart[0]) + (j - gstart[1]) * gsize[0]
                        w[p, k] = wk[0, a] * wk[1, b]
                        gw[p, k, 0] = dwk[0, a] * wk[1, b] * inv_h
                        gw[p, k, 1] = wk[0, a] * dwk[1, b] * inv_h
                    else:
                        idx[p, k] = 0
                        w[p, k] = 0.0
                        gw[p, k, 0] = 0.0
                        gw[p, k, 1] = 0.0
                    k += 1
        else:
            k = 0
            for c in range(npd):
                m = base[2] + c
                for b in range(npd):
                    j = base[1] + b
                    wyz = wk[1, b] * wk[2, c]
                    for a in range(npd):
                        i = base[0] + a
                        if 0 <= i <= ncell[0] and 0 <= j <= ncell[1] and 0 <= m <= ncell[2]:
                            idx[p, k] = (i - gstart[0]) + gsize[0] * (
                                (j - gstart[1]) + (m - gstart[2]) * gsize[1])
                            w[p, k] = wk[0, a] * wyz
                            gw[p, k, 0] = dwk[0, a] * wyz * inv_h
                            gw[p, k, 1] = wk[0, a] * dwk[1, b] * wk[2, c] * inv_h
                            gw[p, k, 2] = wk[0, a] * wk[1, b] * dwk[2, c] * inv_h
                        else:
                            idx[p, k] = 0
                            w[p, k] = 0.0
                            gw[p, k, 0] = 0.0
                            gw[p, k, 1] = 0.0
                            gw[p, k, 2] = 0.0
                        k += 1


class TensorShape:
    """Base of shapes built on :func:`tensor_evaluate`; subclasses set the kernel and sizes."""

    name = ""
    dims = (1, 2, 3)    # -mpm_dim values (petscmpm.dimensions)
    npd = 2             # nodes per direction touched by one particle
    stencil_width = 1   # ghost layers needed by the support
    evaluator = None

    def __init__(self, reader, dim, ppc):
        self.dim = dim
        self.ppc = ppc

    def fields(self):
        """Extra particle fields this shape needs: (name, block size, dtype)."""
        return []

    def nodes_per_particle(self) -> int:
        return self.npd ** self.dim

    def param(self, grid, particles):
        """Real parameter handed to the 1D kernel: (1, dim) shared, or (n, dim)."""
        return np.zeros((1, self.dim))

    def evaluate(self, grid, x, cache, particles=None):
        """Fill ``cache.idx``, ``cache.w``, ``cache.gw`` for positions ``x`` (n, dim)."""
        type(self).evaluator(x, grid.lo, grid.h, np.asarray(grid.ncells, dtype=np.int64),
                             grid.ghost_start, grid.ghost_size, self.param(grid, particles),
                             cache.idx, cache.w, cache.gw)
