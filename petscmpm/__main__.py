"""Run a case from the options database:  mpiexec -n N python -m petscmpm -options_file F."""

from __future__ import annotations

import os
import sys


def main(argv=None) -> int:
    import time

    t_main = time.perf_counter()
    startup = {"interpreter": _process_age()}  # Python's own start before main()
    argv = list(sys.argv if argv is None else argv)
    from petscmpm.cmdline import check_argv

    why = check_argv(argv)  # PETSc would crash, trace back or ignore these
    if why:
        from mpi4py import MPI

        if MPI.COMM_WORLD.Get_rank() == 0:
            print(f"petscmpm: error: {why}", flush=True)
        return 1
    import petsc4py

    # -help is answered by petscmpm itself (PETSc would print its own help on object set-up)
    want_help = "-help" in argv[1:] or "--help" in argv[1:]
    petsc4py.init([a for a in argv if a not in ("-help", "--help")])
    from petsc4py import PETSc

    t_petsc = time.perf_counter()
    from petscmpm.errors import UserError
    from petscmpm.options import OptionReader
    from petscmpm.simulation import Simulation

    t_imports = time.perf_counter()
    startup.update(petsc_init=t_petsc - t_main, imports=t_imports - t_petsc)
    reader = OptionReader(PETSc.Options(), startup=startup)
    files = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "-options_file"]
    reader.base_dir = os.path.dirname(os.path.abspath(files[-1])) if files else os.getcwd()
    try:
        if want_help:
            return _help(reader, PETSc)
        if PETSc.Options().hasName("mpm_stages"):
            from petscmpm.stages import run_stages, stage_files

            run_stages(reader, stage_files(reader, reader.base_dir))
            return 0
        sim = Simulation(reader)
        sim.stop_flag = _stop_on_signals()
        summary = sim.run()
        if summary["status"] == "interrupted":
            sig = sim.stop_signal  # the same on every rank
            if _under_mpiexec() and PETSc.COMM_WORLD.getSize() > 1:
                _abort_with(128 + sig, PETSc)
            return 128 + sig  # the shell's code for death by that signal
    except UserError as err:
        PETSc.Sys.Print(f"petscmpm: error: {err}")
        _quiet_unused(PETSc)
        return 1
    except Exception as err:  # a bug, not bad input: one line, and no rank left waiting
        return _internal_error(err, PETSc)
    return 0


def _process_age():
    """Seconds since this process started (Linux /proc; 0 where it is not available)."""
    import time

    try:
        with open("/proc/self/stat") as fh:
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])  # field 22: starttime
        return max(0.0, time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf(
            "SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0


def _quiet_unused(PETSc):
    """The error said it all: keep PETSc from listing the options the run never reached."""
    db = PETSc.Options()
    for name in db.getAll():
        db.hasName(name)


def _internal_error(err, PETSc):
    import traceback

    comm = PETSc.COMM_WORLD.tompi4py()
    if PETSc.Options().getBool("mpm_debug", False):
        traceback.print_exc()
    print(f"petscmpm: internal error on rank {comm.Get_rank()}: {type(err).__name__}: "
          f"{str(err).splitlines()[0] if str(err) else ''} (-mpm_debug prints the traceback)",
          flush=True)
    _quiet_unused(PETSc)
    if comm.Get_size() > 1:  # the other ranks may wait in a collective call
        comm.Abort(2)
    return 2


def _under_mpiexec():
    return any(k.startswith(("PMI_", "HYDRA_")) for k in os.environ)


def _abort_with(code, PETSc):
    """End an interrupted run of several ranks with MPI_Abort(code) once everything is
    written: MPICH's mpiexec reports a forwarded SIGINT/SIGTERM as success (exit 0) in
    most runs when the ranks exit normally or by the signal, but an abort's code always
    (measured 4/4 for each signal).  A single rank under mpiexec gets 0 whatever it does
    (measured: normal exit, death by the signal, abort); alone it exits 128 + signal."""
    comm = PETSc.COMM_WORLD.tompi4py()
    comm.Barrier()
    sys.stdout.flush()
    sys.stderr.flush()
    comm.Abort(code)


def _stop_on_signals():
    """SIGINT / SIGTERM ask the run to stop at the next step boundary (summary, output and
    checkpoint written); a second SIGINT interrupts at once."""
    import signal

    flag = [0]

    def handler(signum, frame):
        if flag[0] and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag[0] = int(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return flag


def _help(reader, PETSc):
    from petscmpm.catalog import declare_all

    full = declare_all(reader)
    PETSc.Sys.Print("usage: mpiexec -n N python -m petscmpm -options_file options/CASE.opts "
                    "[-option value ...]\n" + full.help_text())
    for line in getattr(full, "broken_plugins", []):
        PETSc.Sys.Print(f"petscmpm: note: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
