"""Convert a run's output (STEM.h5 + STEM.xdmf, petscmpm.io.xdmf, or the per-rank pieces
of petscmpm.io.per_rank) to VTK files or one meshio XDMF series via meshio.

    python -m petscmpm.convert out/slope.xdmf --to vtu      # out/slope_00000123.vtu ... + .pvd
    python -m petscmpm.convert out/slope.xdmf --to xdmf     # out/slope_merged.xdmf (meshio)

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


def steps(stem, grid=False):
    """(key, time, particle points, particle fields, grid points or None, grid fields or
    None) for every output step of a run, in either layout: the gathered STEM.h5 or the
    per-rank pieces STEM_rank<k>.h5 (petscmpm.io.per_rank), merged one step at a time
    (particles sorted by id, grid nodes once)."""
    import h5py

    from petscmpm.io.per_rank import pieces

    files = pieces(stem) or ([stem + ".h5"] if os.path.isfile(stem + ".h5") else [])
    if not files:
        raise SystemExit(f"petscmpm.convert: error: neither {stem + '.h5'!r} nor "
                         f"{stem + '_rank0000.h5'!r} found (give the run's .xdmf or its stem)")
    handles = [h5py.File(f, "r") for f in files]
    try:
        for key in sorted(handles[0]["particles"]):
            groups = [h["particles"][key] for h in handles]
            ids = np.concatenate([g["id"][...] for g in groups])
            order = np.argsort(ids, kind="stable")
            pts = np.concatenate([g["points"][...] for g in groups])[order]
            data = {name: np.concatenate([np.asarray(g[name][...], dtype=np.int64 if
                                                     name == "id" else float)
                                          for g in groups])[order]
                    for name in groups[0] if name not in ("points", "cells")}
            gpts = gdata = None
            if grid and key in handles[0]["grid"]:
                gpts, gdata = _merged_grid(handles, key)
            yield key, float(groups[0].attrs["time"]), pts, data, gpts, gdata
    finally:
        for h in handles:
            h.close()


def _merged_grid(handles, key):
    """The grid nodes of one step: the gathered file's, or the pieces' without the nodes
    two blocks share."""
    f = handles[0]
    gg = f["grid"][key]
    if "grid_lo" in f.attrs:  # the gathered layout
        pts = gg["points"][...] if "points" in gg else _grid_points(f, gg)
        return pts, {"mass": gg["mass"][...], "velocity": gg["velocity"][...]}
    # each output names its block's mesh (a rebalance moves the blocks: io.per_rank)
    pts = np.concatenate([h[h["grid"][key].attrs.get("mesh", "grid_mesh")]["points"][...]
                          for h in handles])
    mass = np.concatenate([h["grid"][key]["mass"][...] for h in handles])
    vel = np.concatenate([h["grid"][key]["velocity"][...] for h in handles])
    _, first = np.unique(np.round(pts, 12), axis=0, return_index=True)
    first = np.sort(first)
    return pts[first], {"mass": mass[first], "velocity": vel[first]}


def convert(xdmf, fmt="vtu", grid=False):
    """Write the files; returns their paths (particles first, then the grid's).  ``fmt``
    vtu or vtk: one file a step and STEM.pvd; xdmf: one meshio series STEM_merged.xdmf
    (+ .h5), what meshio's TimeSeriesReader reads whichever layout the run wrote."""
    import meshio

    stem = xdmf[:-5] if xdmf.endswith(".xdmf") else xdmf
    written, series = [], []
    if fmt == "xdmf":
        import contextlib

        out = os.path.abspath(stem + "_merged.xdmf")
        series_steps = steps(os.path.abspath(stem))
        # meshio's TimeSeriesWriter puts its .h5 in the working directory: write from there
        with contextlib.chdir(os.path.dirname(out)), \
                meshio.xdmf.TimeSeriesWriter(os.path.basename(out)) as writer:
            for k, (_key, time, pts, data, _gp, _gd) in enumerate(series_steps):
                if k == 0:
                    writer.write_points_cells(pts, [("vertex", np.arange(
                        pts.shape[0]).reshape(-1, 1))])
                writer.write_data(time, point_data={**data, "position": pts})
        return [out]
    for key, time, pts, data, gpts, gdata in steps(stem, grid):
        cells = [("vertex", np.arange(pts.shape[0]).reshape(-1, 1))]
        path = f"{stem}_{key}.{fmt}"
        meshio.write(path, meshio.Mesh(pts, cells, point_data=data))
        written.append(path)
        series.append((time, os.path.basename(path)))
        if gpts is not None:
            gpath = f"{stem}_grid_{key}.{fmt}"
            meshio.write(gpath, meshio.Mesh(gpts, [("vertex", np.arange(
                gpts.shape[0]).reshape(-1, 1))], point_data=gdata))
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
    ap.add_argument("--to", default="vtu", choices=("vtu", "vtk", "xdmf"),
                    help="vtu/vtk: a file a step + STEM.pvd; xdmf: one meshio-readable "
                         "series STEM_merged.xdmf (per-rank output merged)")
    ap.add_argument("--grid", action="store_true", help="also the grid's nodes")
    a = ap.parse_args(argv)
    paths = convert(a.xdmf, a.to, a.grid)
    stem = a.xdmf[:-5] if a.xdmf.endswith(".xdmf") else a.xdmf
    print(f"petscmpm.convert: wrote {len(paths)} files"
          + (f" and {stem}.pvd" if a.to != "xdmf" else f": {paths[0]}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
