"""Checks of the command line and its options files before PETSc reads them.

PETSc's own parser stops with a traceback (or, for an options file that includes itself,
a crash) on a file it cannot read, and silently ignores what is not an option
(``--mpm_h 1``, a stray word).  Every rank sees the same command line and files, so every
rank finds the same problem and they all stop together with the same one line.
"""

from __future__ import annotations

import os
import re

MAX_LINE = 4096  # PETSc reads options files line by line into a fixed buffer
NUMBER = re.compile(r"^-(\d|\.\d)")


def check_argv(argv) -> str | None:
    """The first problem of the command line ``argv`` (argv[0] is the program), or None."""
    waiting = False  # the previous word was an option name that may take a value
    for i, w in enumerate(argv[1:], start=1):
        if w.startswith("--") and w not in ("--help",):
            return (f"option {w}: not allowed; PETSc options take one dash "
                    f"(-{w.lstrip('-')})")
        if w.startswith("-") and not (waiting and NUMBER.match(w)):
            waiting = True
            if w == "-options_file":
                if i + 1 >= len(argv):
                    return "option -options_file: missing; give the file's path"
                why = check_options_file(argv[i + 1])
                if why:
                    return why
            continue
        if not waiting:
            return (f"command line: value {w!r} is not allowed; every word must be an option "
                    "-name or the value right after one")
        waiting = False
    return None


def check_options_file(path, seen=()) -> str | None:
    """The first problem of an options file and of those it includes, or None."""
    where = f"option -options_file: value {path!r} is not allowed; "
    real = os.path.realpath(path)
    if real in seen:
        return where + "the file includes itself (through -options_file)"
    if not os.path.exists(path):
        return where + "no such file"
    if os.path.isdir(path):
        return where + "it is a directory"
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        return where + f"it cannot be read ({e.strerror})"
    if b"\0" in data:
        return where + "it is not a text file (NUL byte)"
    if data.startswith(b"\xef\xbb\xbf"):
        return where + "it starts with a UTF-8 byte-order mark; save it without one"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        return where + f"line {line} is not UTF-8 text"
    for n, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0]
        if len(line) >= MAX_LINE:
            return where + f"line {n} is longer than {MAX_LINE - 1} characters"
        if body.count('"') % 2 or body.count("'") % 2:
            return where + f"line {n} has an unterminated quote"
        words = body.split()
        if words and not words[0].startswith("-"):
            return where + (f"line {n} starts with {words[0]!r}; each line is "
                            "'-option [value]' (a value on the next line belongs on its "
                            "option's line)")
        if len(words) >= 2 and words[0] == "-options_file":
            inner = words[1]
            if not os.path.isabs(inner):
                inner = os.path.join(os.path.dirname(path), inner) \
                    if not os.path.exists(inner) else inner
            why = check_options_file(inner, (*seen, real))
            if why:
                return why
    return None
