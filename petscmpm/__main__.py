"""Run a case from the options database:  mpiexec -n N python -m petscmpm -options_file F."""

from __future__ import annotations

import os
import sys


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    import petsc4py

    # -help is answered by petscmpm itself (PETSc would print its own help on object set-up)
    want_help = "-help" in argv[1:] or "--help" in argv[1:]
    petsc4py.init([a for a in argv if a not in ("-help", "--help")])
    from petsc4py import PETSc

    from petscmpm.errors import UserError
    from petscmpm.options import OptionReader
    from petscmpm.simulation import Simulation

    reader = OptionReader(PETSc.Options())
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
            return 130
    except UserError as err:
        PETSc.Sys.Print(f"petscmpm: error: {err}")
        # the error said it all: keep PETSc from listing the options the run never reached
        db = PETSc.Options()
        for name in db.getAll():
            db.hasName(name)
        return 1
    return 0


def _stop_on_signals():
    """SIGINT / SIGTERM ask the run to stop at the next step boundary (summary, output and
    checkpoint written); a second SIGINT interrupts at once."""
    import signal

    flag = [0]

    def handler(signum, frame):
        if flag[0] and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag[0] = 1

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    return flag


def _help(reader, PETSc):
    from petscmpm.catalog import declare_all

    PETSc.Sys.Print("usage: mpiexec -n N python -m petscmpm -options_file options/CASE.opts "
                    "[-option value ...]\n" + declare_all(reader).help_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
