"""Stress recovery by double mapping through the grid (a post-processing of the particle
stress; González Acosta, Vardon, Remmerswaal & Hicks, Comput. Mech. 2020):

    sigma_i = sum_p w_ip m_p sigma_p / m_i,        sigma_p* = sum_i w_ip sigma_i.

With shapes built on the linear hat the particle stress is constant over a cell's particles
(the gradient of a piecewise-linear displacement), so its error at the particles is O(h)
and alternates in sign; the mass-weighted nodal average cancels the alternation and the
interpolation back reproduces a linear stress field exactly, leaving O(h) errors only in
the band of one cell at free or fixed boundaries: O(h^2) in an integral norm.  The recovered
stress is what the docs compare; the solution itself is not changed.
"""

from __future__ import annotations

import numpy as np

from petscmpm import transfer


def recovered_stress(sim):
    """sigma_p* (n, dim^2) of this rank's particles at their current positions.  Collective."""
    from petscmpm.steppers.frames import evaluate_shapes

    dim, parts, grid = sim.dim, sim.particles, sim.grid
    evaluate_shapes(sim)  # at x, or at X0 in the implicit total-Lagrangian frame
    dd = dim * dim
    out = np.empty((parts.local_size, dd))
    dm = grid.dm_with_dof(dim)
    gvec, lvec = dm.createGlobalVec(), dm.createLocalVec()
    with parts.access("stress") as s:
        stress = np.array(s)
    # the P2G's momentum block carries dim components at a time: map them in dim-wide slices
    for c0 in range(0, dd, dim):
        g = sim.assembly.assemble(parts, sim.cache, mode=transfer.MASS_MOMENTUM,
                                  velocity=np.ascontiguousarray(stress[:, c0:c0 + dim]))
        m = g[:, :1]
        with np.errstate(divide="ignore", invalid="ignore"):
            nodal = np.where(m > sim.mass_tol, g[:, 1:1 + dim] / m, 0.0)
        gvec.getArray().reshape(-1, dim)[:] = nodal
        dm.globalToLocal(gvec, lvec)
        transfer.interpolate(sim.cache.idx, sim.cache.w,
                             lvec.getArray(readonly=True).reshape(-1, dim), 0,
                             out[:, c0:c0 + dim])
    gvec.destroy()
    lvec.destroy()
    return out
