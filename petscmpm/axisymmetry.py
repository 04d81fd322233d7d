"""The plane or axisymmetric geometry of a 2D run: one small object asked for the volume
weight and the hoop terms (``-mpm_geometry plane|axisymmetric``).

Axisymmetric (x = r >= 0, y = z; e.g. Sulsky & Schreyer 1996, Nairn & Guilkey 2015): every
quantity of a particle is per radian,

    V_p = r_p A_p,   m_p = rho_0 R_p A_p^0,   V_p = V_p^0 det(F_p) r_p / R_p

(R_p the initial radius, field ``r0``; det F of the (r, z) block times the hoop stretch
F_tt = r_p / R_p).  The weak form adds the hoop strain rate and the hoop stress,

    D_tt = v_r / r  ->  L_tt,p = sum_i N_ip v_r,i / rbar_p         (the velocity gradient's
                                                                     out-of-plane entry)
    f^int_r,i -= sum_p V_p sigma_tt,p N_ip / rbar_p                (the -sigma_tt N V / r term)

both at the radius the weights see, rbar_p = sum_i N_ip r_i, at the start of the step: r_p
itself wherever the shape functions reproduce linear fields; where a uGIMP domain crosses
the axis (its nodes beyond r = 0 do not exist) v_r / r_p would grow without bound as
r_p -> 0 while v_r / rbar_p tends to dv_r/dr.  Nodes on the axis get the symmetry
condition v_r = 0, the roller of the xmin face.  Materials read L_tt from a fifth column
of L (plane strain: no such column, L_tt = 0) and keep sigma_tt in ``stress_zz``.  Totals
reported in summaries (mass, energies, momenta) are 2 pi times the per-radian sums.
"""

from __future__ import annotations

import math

import numba as nb

from petscmpm.errors import UserError
from petscmpm.options import Option
from petscmpm.particles import REAL

OPTIONS = (
    Option("mpm_geometry", "choice", "plane", "2D geometry: plane (strain, per unit "
           "thickness) or axisymmetric (x = r >= 0, y = z; quantities per radian, totals "
           "2 pi times them in summaries)", choices=("plane", "axisymmetric")),
)

# what the hoop terms need from the other plugins
SHAPES = ("linear", "ugimp", "cpgimp", "bspline2", "bspline3", "cpdi1", "cpdi2")
STEPPERS = ("explicit", "genalpha")


class Plane:
    """Plane strain (2D) or uniaxial strain (1D): nothing to add."""

    name = "plane"
    hoop = False
    total_factor = 1.0

    def fields(self):
        return []

    def check(self, sim, stepper_name, shape_name, lo, bcs, reader):
        """Nothing to refuse."""

    def weight(self, particles):
        """Seeded volumes and masses stay per unit thickness."""

    def describe(self):
        return {"geometry": self.name}


class Axisymmetric:
    """Axisymmetric about x = 0 (see the module doc)."""

    name = "axisymmetric"
    hoop = True
    total_factor = 2.0 * math.pi

    def fields(self):
        return [("r0", 1, REAL)]

    def check(self, sim, stepper_name, shape_name, lo, bcs, reader):
        """Refuse what the hoop terms do not reach, with the option to change."""
        if sim.dim != 2:
            raise UserError(f"option -mpm_geometry: value 'axisymmetric' is not allowed with "
                            f"-mpm_dim {sim.dim}; it needs -mpm_dim 2 (x = r, y = z)")
        if lo[0] < 0.0:
            raise UserError(f"option -mpm_geometry: value 'axisymmetric' is not allowed with a "
                            f"domain starting at x = r = {lo[0]:g} m; the radius must be >= 0")
        if stepper_name not in STEPPERS:
            raise UserError(f"option -mpm_stepper: value '{stepper_name}' is not allowed with "
                            f"-mpm_geometry axisymmetric; use {'|'.join(STEPPERS)}")
        if shape_name not in SHAPES:
            raise UserError(f"option -mpm_shape: value '{shape_name}' is not allowed with "
                            f"-mpm_geometry axisymmetric; use {'|'.join(SHAPES)}")
        for opt, bad in (("mpm_twophase", "none"), ("mpm_filter", "none")):
            v = reader.get(opt)
            if v != bad:
                raise UserError(f"option -{opt}: value '{v}' is not allowed with "
                                "-mpm_geometry axisymmetric")
        if lo[0] == 0.0:
            kind = bcs.get("xmin", "free")
            if isinstance(kind, tuple):
                raise UserError(f"option -mpm_bc_xmin: value 'friction:{kind[1]:g}' is not "
                                "allowed with -mpm_geometry axisymmetric and the axis r = 0 "
                                "on the grid; the axis is a symmetry line (roller)")
            if kind == "free":
                if reader.is_set("mpm_bc_xmin"):
                    raise UserError("option -mpm_bc_xmin: value 'free' is not allowed with "
                                    "-mpm_geometry axisymmetric and the axis r = 0 on the grid; "
                                    "the axis is a symmetry line (roller, the default there)")
                bcs["xmin"] = "roller"  # the symmetry of the axis: v_r = 0 on r = 0

    def adopt_materials(self, material):
        """Mark every material for the hoop terms; refuse those without them."""
        for m in getattr(material, "materials", (material,)):
            if not getattr(m, "axisymmetric_capable", False):
                raise UserError(f"option -mpm_material: value '{m.name}' is not allowed with "
                                "-mpm_geometry axisymmetric; use linear_elastic, tresca or "
                                "mohr_coulomb")
            m.hoop = True

    def weight(self, particles):
        """Seeded areas and masses become per radian: V_p^0 = R_p A_p, m_p = rho R_p A_p."""
        with particles.access("x", "r0", "vol0", "mass") as (x, r0, v0, m):
            r0[:, 0] = x[:, 0]
            v0[:, 0] *= x[:, 0]
            m[:, 0] *= x[:, 0]

    def hoop_rate(self, cache, grid_local, col, L, grid):
        """L[:, 4] = sum_i N_ip v_r,i / rbar_p of grid column ``col`` (the hoop strain
        rate), rbar_p = sum_i N_ip r_i."""
        hoop_rate(cache.idx, cache.w, grid_local, col, grid.lo[0], grid.h, grid.ghost_start[0],
                  grid.ghost_size[0], L)

    def describe(self):
        return {"geometry": self.name, "totals_factor": self.total_factor}


def require(reader, case_name):
    """A case that is axisymmetric by nature refuses -mpm_geometry plane (before the
    simulation reads it)."""
    reader.declare(*OPTIONS)
    if reader.get("mpm_geometry") != "axisymmetric":
        raise UserError("option -mpm_geometry: value 'plane' is not allowed with case "
                        f"{case_name}; use axisymmetric")


def make(reader, dim):
    """The geometry of this run from ``-mpm_geometry`` (1D runs are plane)."""
    reader.declare(*OPTIONS)
    if dim == 1 and not reader.is_set("mpm_geometry"):
        return Plane()
    return Axisymmetric() if reader.get("mpm_geometry") == "axisymmetric" else Plane()


@nb.njit(cache=True)
def hoop_rate(idx, w, grid, col, lo, h, gstart, gsize, L):
    """L_p[4] = sum_k w_pk v_r(node k) / rbar_p with rbar_p = sum_k w_pk r_k (D_tt = v_r / r
    at the radius the weights see: r_p where they reproduce linear fields; a uGIMP domain
    that crosses the axis loses the weight of the nodes beyond it, and v_r / r_p would
    grow without bound as r_p -> 0 while v_r / rbar_p stays v_r'(0)).  On the axis itself
    (rbar = 0: all weight on r = 0 nodes) D_tt = dv_r/dr, its limit."""
    n, nn = w.shape
    for p in range(n):
        s = 0.0
        rbar = 0.0
        for k in range(nn):
            i = idx[p, k]
            s += w[p, k] * grid[i, col]
            rbar += w[p, k] * (lo + h * (i % gsize + gstart))
        L[p, 4] = s / rbar if rbar > 1e-12 * h else L[p, 0]
