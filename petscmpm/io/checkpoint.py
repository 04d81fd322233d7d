"""Checkpoints: the whole state of a run in one HDF5 file, written atomically.

``-mpm_checkpoint STEM -mpm_checkpoint_interval K`` writes ``STEM-<step>.h5`` every K steps
(and at the end of the run): every particle field of every rank, in each rank's local order
(``/particles/<field>``, ``/particles/rank_counts``), the time, the step, the stepper's and
the case's state (attributes of ``/state``).  Rank 0 writes ``STEM-<step>.h5.tmp`` and
renames it (a rename is atomic on POSIX), so a run killed at any moment leaves the
previous checkpoints intact; the last two are kept.  The attribute ``complete`` is written
last, and a file without it (or that HDF5 cannot open) is refused in one line.

With ``-mpm_output_layout per_rank`` no rank gathers the particles: every rank writes its
own ``STEM-<step>_rank<k>.h5`` (its fields in local order, atomically), and rank 0 then
``STEM-<step>.h5`` without particles — the scalars, the stepper's and case's state and the
attribute ``pieces`` — which is the file a restart names; it is renamed into place last, so
a checkpoint is complete only when all its pieces are.

``-mpm_restart FILE`` continues from a checkpoint.  On the rank count that wrote it every
rank takes back its own rows in their order, so the continued run repeats the uninterrupted
one bit for bit; on another rank count each particle goes to the rank owning its cell
(the same result to round-off).  The run's set-up (seeding, initial stress, excavation at
the start) is replaced by the checkpoint's state; fields the checkpoint lacks (a material
changed between stages) start at zero and the materials adopt the state (``adopt``).
"""

from __future__ import annotations

import glob
import os
import re

import numpy as np

from petscmpm.errors import UserError

FORMAT = "petscmpm-checkpoint-1"


def collect(sim):
    """The run's state as a dict on rank 0 (an empty dict elsewhere: ``restore`` reads
    rank 0's).  Collective."""
    parts = sim.particles
    names = sorted(parts.fields)
    with parts.access(*names) as views:
        local = [np.array(v) for v in (views if len(names) > 1 else [views])]
    gathered = sim.mpi.gather(local, root=0)
    stepper = sim.stepper.checkpoint_state() if hasattr(sim.stepper, "checkpoint_state") \
        else {}
    stepper_all = sim.mpi.gather(stepper, root=0)
    if sim.mpi.rank != 0:
        return {}
    fields = {n: np.concatenate([r[k] for r in gathered]) for k, n in enumerate(names)}
    counts = np.array([r[0].shape[0] for r in gathered], dtype=np.int64)
    return {"fields": fields, "rank_counts": counts, "time": sim.time, "step": sim.step_count,
            "stepper": stepper_all, "case": sim.case.state(), "case_name": sim.case_name,
            "dim": sim.dim, "deleted": parts.deleted, "migrated": sim.migrated,
            "run": dict(getattr(sim, "run_state", {}))}


def local_state(sim):
    """The run's state as ``collect`` gives it, but every rank keeping its own particles
    (``"kind": "local"``): the in-memory restart of a rebalance (petscmpm.balance), where no
    rank may hold all particles.  The small per-rank dicts (stepper, couplings) are
    allgathered, the case's is rank 0's, as a checkpoint holds them.  Collective."""
    parts = sim.particles
    names = sorted(parts.fields)
    with parts.access(*names) as views:
        fields = {n: np.array(v) for n, v in zip(names, views if len(names) > 1 else [views],
                                                 strict=True)}
    stepper = sim.stepper.checkpoint_state() if hasattr(sim.stepper, "checkpoint_state") \
        else {}
    return {"kind": "local", "fields": fields, "time": sim.time, "step": sim.step_count,
            "stepper": sim.mpi.allgather(stepper), "case": sim.mpi.bcast(sim.case.state()),
            "case_name": sim.case_name, "dim": sim.dim, "deleted": parts.deleted,
            "migrated": sim.migrated, "run": dict(getattr(sim, "run_state", {}))}


def piece_path(path, rank):
    """The per-rank piece ``rank`` of checkpoint ``path`` (STEM-<step>.h5)."""
    return f"{path[:-3]}_rank{rank:04d}.h5"


def write(sim, stem, keep=2, per_rank=False):
    """Write ``STEM-<step>.h5`` atomically and drop all but the last ``keep``; with
    ``per_rank`` every rank its own piece first.  Collective."""
    path = f"{stem}-{sim.step_count}.h5"
    if per_rank:
        return _write_pieces(sim, stem, path, keep)
    state = collect(sim)
    if sim.mpi.rank == 0:
        import h5py

        d = os.path.dirname(os.path.abspath(path))
        os.makedirs(d, exist_ok=True)
        tmp = path + ".tmp"
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            gp = f.create_group("particles")
            for name, a in state["fields"].items():
                gp[name] = a
            gp["rank_counts"] = state["rank_counts"]
            st = f.create_group("state")
            for key in ("time", "step", "case_name", "dim", "deleted", "migrated"):
                st.attrs[key] = state[key]
            _put(st.create_group("case"), state["case"])
            _put(st.create_group("run"), state["run"])
            sg = st.create_group("stepper")
            for r, s in enumerate(state["stepper"]):
                _put(sg.create_group(str(r)), s)
            f.attrs["complete"] = 1
        os.replace(tmp, path)
        _drop_old(stem, keep)
    sim.mpi.Barrier()
    return path


def _drop_old(stem, keep):
    """Remove all but the last ``keep`` checkpoints of ``stem`` and their pieces."""
    for old in _checkpoints(stem)[:-keep]:
        for piece in glob.glob(glob.escape(old[:-3]) + "_rank*.h5"):
            os.remove(piece)
        os.remove(old)


def _write_pieces(sim, stem, path, keep):
    """Every rank its particle fields (no gather), then rank 0 the manifest.  Collective."""
    import h5py

    parts, mpi = sim.particles, sim.mpi
    names = sorted(parts.fields)
    piece = piece_path(path, mpi.rank)
    os.makedirs(os.path.dirname(os.path.abspath(piece)), exist_ok=True)
    with parts.access(*names) as views, h5py.File(piece + ".tmp", "w") as f:
        f.attrs["format"] = FORMAT
        gp = f.create_group("particles")
        for name, a in zip(names, views if len(names) > 1 else [views], strict=True):
            gp[name] = np.asarray(a)
        f.attrs["complete"] = 1
    os.replace(piece + ".tmp", piece)
    counts = mpi.gather(parts.local_size, root=0)
    stepper = sim.stepper.checkpoint_state() if hasattr(sim.stepper, "checkpoint_state") \
        else {}
    stepper_all = mpi.gather(stepper, root=0)
    mpi.Barrier()  # every piece is in place before the manifest names them
    if mpi.rank == 0:
        tmp = path + ".tmp"
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["pieces"] = mpi.size
            f.create_group("particles")["rank_counts"] = np.asarray(counts, dtype=np.int64)
            st = f.create_group("state")
            for key, value in (("time", sim.time), ("step", sim.step_count),
                               ("case_name", sim.case_name), ("dim", sim.dim),
                               ("deleted", parts.deleted), ("migrated", sim.migrated)):
                st.attrs[key] = value
            _put(st.create_group("case"), sim.case.state())
            _put(st.create_group("run"), dict(getattr(sim, "run_state", {})))
            sg = st.create_group("stepper")
            for r, st_r in enumerate(stepper_all):
                _put(sg.create_group(str(r)), st_r)
            f.attrs["complete"] = 1
        os.replace(tmp, path)
        _drop_old(stem, keep)
    mpi.Barrier()
    return path


def _put(group, d):
    for k, v in d.items():
        group.attrs[k] = v


def _checkpoints(stem):
    """Existing checkpoint files of ``stem``, oldest step first."""
    pat = re.compile(re.escape(os.path.basename(stem)) + r"-(\d+)\.h5$")
    found = []
    for p in glob.glob(stem + "-*.h5"):
        m = pat.search(os.path.basename(p))
        if m:
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def read(path, mpi, option="mpm_restart"):
    """The state of checkpoint ``path`` on rank 0 (None elsewhere); a missing, truncated or
    foreign file is a one-line error on every rank.  Collective."""
    state, err = None, None
    if mpi.rank == 0:
        try:
            state = _read(path)
        except UserError as exc:
            err = str(exc)
        except Exception as exc:  # h5py/HDF5 errors of a damaged file
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            err = f"option -{option}: value {path!r} is not allowed; not a readable " \
                  f"checkpoint ({first})"
    err = mpi.bcast(err, root=0)
    if err:
        raise UserError(err)
    return state


def run_scalars(path, mpi):
    """The run scalars (``run_state``: the stage it was written in, ...) of checkpoint
    ``path`` on every rank, {} when it is not readable (``read`` then says why).
    Collective."""
    out = {}
    if mpi.rank == 0:
        try:
            import h5py

            with h5py.File(path, "r") as f:
                out = {k: v.item() if hasattr(v, "item") else v
                       for k, v in f["state"]["run"].attrs.items()}
        except Exception:  # noqa: BLE001 - the full read reports it
            out = {}
    return mpi.bcast(out, root=0)


def _read(path):
    import h5py

    if not os.path.isfile(path):
        raise UserError(f"option -mpm_restart: value {path!r} is not allowed; no such file")
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT or not f.attrs.get("complete", 0):
            raise UserError(f"option -mpm_restart: value {path!r} is not allowed; not a "
                            "complete petscmpm checkpoint (interrupted while writing?)")
        gp = f["particles"]
        pieces = int(f.attrs.get("pieces", 0))
        if pieces:  # per-rank: the fields stay in the pieces, read by every rank (restore)
            missing = [p for p in (piece_path(path, r) for r in range(pieces))
                       if not os.path.isfile(p)]
            if missing:
                raise UserError(f"option -mpm_restart: value {path!r} is not allowed; its "
                                f"piece {missing[0]!r} is missing")
            with h5py.File(piece_path(path, 0), "r") as f0:
                fields = {k: None for k in f0["particles"]}  # names only
        else:
            fields = {k: gp[k][...] for k in gp if k != "rank_counts"}
        st = f["state"]
        out = {k: st.attrs[k] for k in st.attrs}
        out["pieces"] = [piece_path(path, r) for r in range(pieces)]
        out["fields"] = fields
        out["rank_counts"] = gp["rank_counts"][...]
        out["case"] = dict(st["case"].attrs)
        out["run"] = dict(st["run"].attrs)
        sg = st["stepper"]
        out["stepper"] = [dict(sg[str(r)].attrs) for r in range(len(sg))]
    return out


def restore(sim, state):
    """Replace the particles and the run's counters by ``state`` (from ``collect`` or
    ``read``, on rank 0).  Collective."""
    mpi, parts, grid = sim.mpi, sim.particles, sim.grid
    meta = None
    if mpi.rank == 0:
        if int(state["dim"]) != sim.dim:
            meta = f"the checkpoint is {int(state['dim'])}D, this run -mpm_dim {sim.dim}"
        else:
            missing = [n for n in ("x", "id") if n not in state["fields"]]
            meta = f"the checkpoint lacks the fields {missing}" if missing else None
    meta = mpi.bcast(meta, root=0)
    if meta:
        raise UserError(f"option -mpm_restart: the state cannot continue this run: {meta}")
    # every rank holds its own share (local_state); read() gives rank 0 the state, None elsewhere
    local = isinstance(state, dict) and state.get("kind") == "local"
    pieces = None if local else mpi.bcast(state.get("pieces") if mpi.rank == 0 else None,
                                          root=0)
    same_layout = False
    chunks = None
    if local:
        mine, same_layout = state["fields"], True
    elif pieces:
        mine, same_layout = _read_share(sim, pieces)
    elif mpi.rank == 0:
        fields = state["fields"]
        counts = np.asarray(state["rank_counts"])
        same_layout = counts.size == mpi.size
        if same_layout:
            bounds = np.concatenate([[0], np.cumsum(counts)])
            rows = [np.arange(bounds[r], bounds[r + 1]) for r in range(mpi.size)]
        else:
            owner = grid.owner_rank_of_cells(grid.cell_of(fields["x"]))
            rows = [np.flatnonzero(owner == r) for r in range(mpi.size)]
        chunks = [{k: a[r] for k, a in fields.items()} for r in rows]
    if not pieces and not local:
        mine = mpi.scatter(chunks, root=0)
        same_layout = mpi.bcast(same_layout, root=0)
    n = mine["x"].shape[0]
    parts.swarm.setLocalSizes(n, max(16, n // 10))
    missing = []
    for name in parts.fields:
        with parts.access(name) as a:
            if name in mine:
                a[:] = mine[name].reshape(a.shape)
            else:
                a[:] = 0
                missing.append(name)
    parts.forget_classification()
    if parts.nbodies:
        parts.group_by_body()
    scalars = None
    if mpi.rank == 0:
        scalars = {k: state[k] for k in ("time", "step", "deleted", "migrated")}
        scalars.update(case=state["case"], run=state["run"], stepper=state["stepper"])
    scalars = mpi.bcast(scalars, root=0)
    sim.time = float(scalars["time"])
    sim.step_count = int(scalars["step"])
    parts.deleted = int(scalars["deleted"])
    sim.migrated = int(scalars["migrated"])
    sim.case.restore_state(scalars["case"])
    sim.run_state = dict(scalars["run"])
    if hasattr(sim.stepper, "restore_checkpoint_state"):
        sim.stepper.restore_checkpoint_state(scalars["stepper"], mpi.rank, same_layout)
    return missing


def _read_share(sim, pieces):
    """This rank's particles from per-rank pieces: its own piece on the rank count that
    wrote them (bit-identical continuation), else the rows of every piece whose cell it
    owns, one piece in memory at a time.  Returns (fields, same layout)."""
    import h5py

    mpi, grid = sim.mpi, sim.grid
    if len(pieces) == mpi.size:
        with h5py.File(pieces[mpi.rank], "r") as f:
            return {k: f["particles"][k][...] for k in f["particles"]}, True
    share = {}
    for path in pieces:
        with h5py.File(path, "r") as f:
            gp = f["particles"]
            x = gp["x"][...]
            rows = np.flatnonzero(grid.owner_rank_of_cells(grid.cell_of(x)) == mpi.rank)
            for k in gp:
                share.setdefault(k, []).append(gp[k][...][rows])
    return {k: np.concatenate(v) for k, v in share.items()}, False


def rank_share(states, key, rank, same_layout):
    """A per-rank additive quantity (external work) after a restore: the rank's own on
    the same layout, else the total on rank 0 and zero elsewhere."""
    if same_layout:
        return float(states[rank].get(key, 0.0))
    return float(sum(s.get(key, 0.0) for s in states)) if rank == 0 else 0.0
