"""Convert a run's output (STEM.h5 + STEM.xdmf, petscmpm.io.xdmf) to VTK files via meshio.

    python -m petscmpm.convert out/slope.xdmf --to vtu      # out/slope_00000123.vtu ... + .pvd

Every output step becomes one file of the particles (a vertex cell per particle, every
written field as point data; vectors and tensors with 3 and 9 components as ParaView
expects them) and the series a ParaView collection STEM.pvd with the times.  ``--grid``
also writes the grid's nodes with their mass and velocity.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def convert(xdmf, fmt="vtu", grid=False):
    """Write the files; returns their paths (particles first, then the grid's)."""
    import h5py
    import meshio

    stem = xdmf[:-5] if xdmf.endswith(".xdmf") else xdmf
    h5 = stem + ".h5"
    if not os.path.isfile(h5):
        raise SystemExit(f"petscmpm.convert: error: {h5!r} not found (give the run's "
                         ".xdmf or its stem)")
    written, series = [], []
    with h5py.File(h5, "r") as f:
        for key in sorted(f["particles"]):
            g = f["particles"][key]
            pts = g["points"][...]
            data = {name: np.asarray(g[name][...], dtype=float) for name in g
                    if name != "points"}
            cells = [("vertex", np.arange(pts.shape[0]).reshape(-1, 1))]
            path = f"{stem}_{key}.{fmt}"
            meshio.write(path, meshio.Mesh(pts, cells, point_data=data))
            written.append(path)
            series.append((float(g.attrs["time"]), os.path.basename(path)))
            if grid and key in f["grid"]:
                gg = f["grid"][key]
                gpath = f"{stem}_grid_{key}.{fmt}"
                if "points" in gg:
                    gpts = gg["points"][...]
                else:
                    gpts = _grid_points(f, gg)
                meshio.write(gpath, meshio.Mesh(gpts, [("vertex", np.arange(
                    gpts.shape[0]).reshape(-1, 1))], point_data={
                    "mass": gg["mass"][...], "velocity": gg["velocity"][...]}))
                written.append(gpath)
    with open(stem + ".pvd", "w") as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                 "<Collection>\n")
        for t, name in series:
            fh.write(f'<DataSet timestep="{t!r}" file="{name}"/>\n')
        fh.write("</Collection>\n</VTKFile>\n")
    return written


def _grid_points(f, gg):
    """Node coordinates (x fastest) of a 2D grid output from the file's grid attributes."""
    lo, h, n = f.attrs["grid_lo"], float(f.attrs["grid_h"]), f.attrs["grid_nnodes"]
    X, Y = np.meshgrid(lo[0] + h * np.arange(n[0]), lo[1] + h * np.arange(n[1]))
    return np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("xdmf", help="the run's STEM.xdmf (or STEM)")
    ap.add_argument("--to", default="vtu", choices=("vtu", "vtk"))
    ap.add_argument("--grid", action="store_true", help="also the grid's nodes")
    a = ap.parse_args(argv)
    paths = convert(a.xdmf, a.to, a.grid)
    print(f"petscmpm.convert: wrote {len(paths)} files and "
          f"{(a.xdmf[:-5] if a.xdmf.endswith('.xdmf') else a.xdmf)}.pvd")
    return 0


if __name__ == "__main__":
    sys.exit(main())
