"""A small seeded sample of the command-line fuzzer (petscmpm/fuzz.py; longer runs:
python -m petscmpm.fuzz --cases 500)."""

from __future__ import annotations

import tempfile

from mpmtest import COMM, all_true, clean_env

from petscmpm import fuzz


def test_generated_bad_invocations_keep_the_one_line_promise():
    # Claim: 12 generated invocations (typos, bad values, broken options files, stray
    # words, unwritable outputs, random combinations; seed 2026) each either run or stop
    # with exit code 1 and exactly one 'petscmpm: error:' line: no traceback, no internal
    # error, no hang (60 s), on 2 ranks for the first 8 and 1 rank for the rest.
    broken = []
    names = fuzz.option_names()  # on every rank: it touches PETSc's options database
    if COMM.rank == 0:
        with tempfile.TemporaryDirectory() as tmp:
            for k, args in enumerate(fuzz.cases(12, 2026, tmp, names)):
                why = fuzz.check(args, 2 if k < 8 else 1, 60.0, env=clean_env())
                if why:
                    broken.append((k, why, " ".join(args)))
    broken = COMM.bcast(broken, root=0)
    assert all_true(not broken), broken
