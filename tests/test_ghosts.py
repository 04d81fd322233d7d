"""The ghost exchange that leaves the owned values in place (petscmpm/ghosts.py) against the
DMDA's own DMLocalToGlobal / DMGlobalToLocal, on 2 ranks."""

from __future__ import annotations

import numpy as np
import pytest
from mpmtest import COMM, all_true
from petsc4py import PETSc

from petscmpm.ghosts import GhostExchange


def _dmda(dim, procs, dof=3, width=2):
    sizes = (13, 11)[:dim] if dim == 2 else (17,)
    return PETSc.DMDA().create(dim=dim, dof=dof, sizes=sizes, proc_sizes=procs,
                               stencil_type=PETSc.DMDA.StencilType.BOX, stencil_width=width,
                               boundary_type=(PETSc.DM.BoundaryType.NONE,) * dim,
                               comm=PETSc.COMM_WORLD)


@pytest.mark.parametrize("dim,procs,aliased", [(2, (1, COMM.size), True),
                                               (1, (COMM.size,), True),
                                               (2, (COMM.size, 1), False)],
                         ids=["2d-1xP", "1d", "2d-Px1"])
def test_ghost_exchange_equals_the_dmda_exchange(dim, procs, aliased):
    # Claim: on a layout whose owned nodes are one block of the ghosted local array (1D,
    # 2D split along y only) the global vector lives on that block and the exchange moves
    # the ghosts only; its sums and ghost values are DMLocalToGlobal(ADD)'s and
    # DMGlobalToLocal's bit for bit (the owner's value, then the ghosts': the same order);
    # other layouts use the DMDA's exchange.  Random local values (several ranks add to the
    # same ghost-shared nodes).
    da = _dmda(dim, procs)
    loc, glob = da.createLocalVec(), da.createGlobalVec()
    ex = GhostExchange(da, loc, glob)
    ref_loc, ref_glob = da.createLocalVec(), da.createGlobalVec()
    rng = np.random.default_rng(7 + COMM.rank)
    values = rng.standard_normal(loc.getSize())
    loc.getArray()[:] = values
    ref_loc.getArray()[:] = values
    ex.add_ghosts()
    ref_glob.zeroEntries()
    da.localToGlobal(ref_loc, ref_glob, addv=PETSc.InsertMode.ADD_VALUES)
    same_sum = np.array_equal(glob.getArray(), ref_glob.getArray())
    ex.fill_ghosts()
    da.globalToLocal(ref_glob, ref_loc)
    same_fill = np.array_equal(loc.getArray(), ref_loc.getArray())
    PETSc.Sys.Print(f"\n{dim}D {procs}: aliased {ex.aliased}, sums equal {same_sum}, "
                    f"ghosts equal {same_fill}")
    assert all_true(same_sum and same_fill and ex.aliased == (aliased and COMM.size > 1))
