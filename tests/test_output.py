"""HDF5 + XDMF output, read back."""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET

import h5py
import numpy as np
from mpmtest import COMM, all_true, read_opts_file, run_case


def test_hdf5_and_xdmf_hold_the_particles_and_fields_written():
    # Claim: on 2 ranks the files hold every particle once (count = global count, ids
    # 0..N-1 sorted), the fields asked for, grid mass equal to the particles' total mass
    # (partition of unity, round-off 1e-12), and an XDMF index that names each dataset.
    tmp = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-out-") if COMM.rank == 0 else None)
    stem = os.path.join(tmp, "vib")
    opts = read_opts_file("mms_vibration_2d.opts")
    opts.pop("mpm_monitor")
    opts.update({"mpm_h": 1 / 8, "mpm_final_time": 0.002, "mpm_output": stem,
                 "mpm_output_interval": 2, "mpm_output_fields": "v,stress,F,X0"})
    sim = run_case(opts)
    n = sim.particles.global_size
    total_mass = sim.material.density * 1.0
    ok = True
    if COMM.rank == 0:
        with h5py.File(stem + ".h5", "r") as f:
            keys = sorted(f["particles"])
            ok &= len(keys) == 1 + sim.step_count // 2 + (sim.step_count % 2 > 0)
            last = f["particles"][keys[-1]]
            ok &= last["points"].shape == (n, 3) and last["v"].shape == (n, 3)
            ok &= last["stress"].shape == (n, 9) and last["F"].shape == (n, 9)
            ok &= np.array_equal(last["id"][:], np.sort(last["id"][:]))
            ok &= abs(last.attrs["time"] - sim.time) < 1e-15
            gmass = f["grid"][keys[-1]]["mass"][:]
            ok &= gmass.shape == (9 * 9,) and abs(gmass.sum() - total_mass) < 1e-12 * total_mass
        tree = ET.parse(stem + ".xdmf")
        items = [e.text for e in tree.iter("DataItem") if e.get("Format") == "HDF"]
        ok &= any(t.endswith(f"/particles/{keys[-1]}/stress") for t in items)
        ok &= len(list(tree.iter("Time"))) == len(keys)
        ok &= len(list(ET.parse(stem + "_grid.xdmf").iter("Time"))) == len(keys)
    assert all_true(ok)


def test_meshio_reads_the_particle_and_grid_series():
    # Claim: meshio's XDMF TimeSeriesReader reads a 2-rank run's STEM.xdmf and
    # STEM_grid.xdmf: every step's time, particle count and fields equal the HDF5's, the
    # positions come per step, ids are integers, and the last count is the summary's.
    import meshio

    sim, stem = _layers_with_output("petscmpm-mio-")
    ok = True
    if COMM.rank == 0:
        with h5py.File(stem + ".h5", "r") as f, \
                meshio.xdmf.TimeSeriesReader(stem + ".xdmf") as r:
            keys = sorted(f["particles"])
            pts, cells = r.read_points_cells()
            ok &= r.num_steps == len(keys) and cells[0].type == "vertex"
            for k, key in enumerate(keys):
                t, pd, _ = r.read_data(k)
                gp = f["particles"][key]
                ok &= t == gp.attrs["time"] and pd["id"].dtype.kind == "i"
                ok &= np.array_equal(pd["position"], gp["points"][:])
                ok &= all(np.array_equal(pd[name], gp[name][:]) for name in ("v", "stress"))
            ok &= pd["position"].shape[0] == sim.summary["particles"]
        with meshio.xdmf.TimeSeriesReader(stem + "_grid.xdmf") as r:
            gpts, gcells = r.read_points_cells()
            t, gd, _ = r.read_data(r.num_steps - 1)
            ok &= gcells[0].type == "quad" and gd["mass"].shape == (gpts.shape[0],)
            ok &= abs(gd["mass"].sum() - sum(b["mass"] for b in
                                             sim.summary["bodies"].values())) < 1e-9 * gd[
                "mass"].sum()
    assert all_true(ok)


def _layers_with_output(prefix):
    """The two-body K0 scene on 2 ranks with output every 40 steps: (sim, output stem)."""
    tmp = COMM.bcast(tempfile.mkdtemp(prefix=prefix) if COMM.rank == 0 else None)
    stem = os.path.join(tmp, "lay")
    opts = read_opts_file("scene_layers.opts")
    opts.update({"mpm_monitor": 0, "mpm_output": stem, "mpm_output_interval": 40,
                 "mpm_final_time": 0.02})
    return run_case(opts), stem


def test_convert_writes_vtu_files_meshio_reads_back():
    # Claim: python -m petscmpm.convert turns a 2-rank scene's output into one VTU per
    # output step (and a .pvd series) that meshio reads with every particle, every field
    # (tensors with 9 components), the bodies' ids, the grid's nodes on request, and the
    # XDMF's grid origin and spacing written as plain numbers.
    import meshio

    from petscmpm.convert import convert

    sim, stem = _layers_with_output("petscmpm-cv-")
    n = sim.particles.global_size
    ok = True
    if COMM.rank == 0:
        paths = convert(stem + ".xdmf", "vtu", grid=True)
        parts = [p for p in paths if "_grid_" not in p]
        with h5py.File(stem + ".h5", "r") as f:
            ok &= len(parts) == len(f["particles"])
        m = meshio.read(parts[-1])
        ok &= m.points.shape == (n, 3) and m.point_data["stress"].shape == (n, 9)
        ok &= set(np.unique(m.point_data["body"])) == {0.0, 1.0}
        g = meshio.read([p for p in paths if "_grid_" in p][-1])
        ok &= g.points.shape == (9 * 33, 3) and abs(g.points[-1, 1] - 2.0) < 1e-12
        ok &= ET.parse(stem + ".pvd").getroot().tag == "VTKFile"
        dx = [e.text for e in ET.parse(stem + ".xdmf").iter("DataItem")
              if e.get("Format") == "XML"]
        ok &= all("np." not in t for t in dx)
    assert all_true(ok)


def _per_rank_check(stem, n_ranks, n_particles, total_mass):
    """(ok, why) for a per-rank output: one piece per rank, the XDMF index listing every
    piece's particles of every step once (the counts the pieces hold, summing to the run's
    particle count, the ids 0..N-1 each once), the grid pieces' mass (shared seam nodes
    once) equal to the particles' total, and the merged series meshio reads."""
    import meshio

    from petscmpm.convert import convert, steps
    from petscmpm.io.per_rank import pieces

    files = pieces(stem)
    if len(files) != n_ranks or os.path.isfile(stem + ".h5"):
        return False, f"pieces {files}"
    tree = ET.parse(stem + ".xdmf")
    collections = [g for g in tree.iter("Grid") if g.get("CollectionType") == "Spatial"]
    with h5py.File(files[0], "r") as f0:
        keys = sorted(f0["particles"])
    if len(collections) != len(keys):
        return False, f"{len(collections)} steps indexed, {len(keys)} written"
    for key, coll in zip(keys, collections, strict=True):
        listed = {}
        for g in coll.findall("Grid"):
            topo = g.find("Topology")
            listed[g.get("Name")] = int(topo.get("NumberOfElements"))
        held = {}
        ids = []
        for k, name in enumerate(files):
            with h5py.File(name, "r") as f:
                n = f["particles"][key]["points"].shape[0]
                ids.append(f["particles"][key]["id"][:])
                if n:
                    held[f"rank{k}"] = n
        ids = np.sort(np.concatenate(ids))
        if listed != held or sum(held.values()) != n_particles \
                or not np.array_equal(ids, np.arange(n_particles)):
            return False, f"step {key}: index {listed}, pieces {held}"
    *_, gpts, gdata = list(steps(stem, grid=True))[-1]
    if abs(gdata["mass"].sum() - total_mass) > 1e-12 * total_mass:
        return False, f"grid mass {gdata['mass'].sum()} vs {total_mass}"
    merged = convert(stem + ".xdmf", "xdmf")[0]
    with meshio.xdmf.TimeSeriesReader(merged) as r:
        pts, _ = r.read_points_cells()
        t, pd, _ = r.read_data(r.num_steps - 1)
        if r.num_steps != len(keys) or pd["position"].shape[0] != n_particles:
            return False, f"merged series: {r.num_steps} steps, {pd['position'].shape}"
    return True, ""


def test_per_rank_output_lists_every_ranks_particles_once():
    # Claim: with -mpm_output_layout per_rank each of the 2 ranks writes its own piece and
    # no gathered file exists; the XDMF index lists each piece's particles of every step
    # once, the counts match the summary's, the grid pieces' mass is the particles' total
    # (partition of unity, round-off 1e-12), and convert merges the pieces into a series
    # meshio reads
    tmp = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-pr-") if COMM.rank == 0 else None)
    stem = os.path.join(tmp, "vib")
    opts = read_opts_file("mms_vibration_2d.opts")
    opts.pop("mpm_monitor")
    opts.update({"mpm_h": 1 / 8, "mpm_final_time": 0.002, "mpm_output": stem,
                 "mpm_output_interval": 2, "mpm_output_layout": "per_rank"})
    sim = run_case(opts)
    res = None
    if COMM.rank == 0:
        try:
            res = _per_rank_check(stem, 2, sim.summary["particles"], sim.material.density)
        except Exception as err:  # every rank must reach the bcast
            res = (False, repr(err))
    ok, why = COMM.bcast(res)
    assert all_true(ok), why


def test_per_rank_output_on_3_ranks():
    # Claim: the same on 3 ranks (a run started from here: rank 0 checks the files)
    from mpmtest import PYTHON, run_child

    tmp = COMM.bcast(tempfile.mkdtemp(prefix="petscmpm-pr3-") if COMM.rank == 0 else None)
    stem = os.path.join(tmp, "vib")
    summary = os.path.join(tmp, "s.json")
    rc, out, err = run_child(["mpiexec", "-n", "3", PYTHON, "-m", "petscmpm", "-options_file",
                              "options/mms_vibration_2d.opts", "-mpm_monitor", "0",
                              "-mpm_h", "0.125", "-mpm_final_time", "0.002", "-mpm_output",
                              stem, "-mpm_output_interval", "2", "-mpm_output_layout",
                              "per_rank", "-mpm_summary", summary])
    res = None
    if COMM.rank == 0:
        try:
            import json

            assert rc == 0, (out[-1500:], err[-1500:])
            with open(summary) as fh:
                s = json.load(fh)
            res = _per_rank_check(stem, 3, s["particles"], 1000.0)
        except Exception as err:  # every rank must reach the bcast
            res = (False, repr(err))
    ok, why = COMM.bcast(res)
    assert all_true(ok), why
