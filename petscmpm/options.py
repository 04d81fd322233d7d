"""Typed, validated access to the PETSc options database.

Every petscmpm option is declared once as an :class:`Option` (name, type, default, help,
allowed values).  Plugins declare their options; :class:`OptionReader` reads them through
``PETSc.Options``, validates each value, remembers what was read and, at the end of
set-up, refuses every option under a petscmpm prefix that nobody read (unknown or unused),
and every option outside any known prefix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from petscmpm.errors import OptionError, UserError

# PETSc's own general options a run may legitimately carry (logging, debugging,
# options-file handling), by exact name: a typo of one (-log_veiw) is an unknown option.
# Solver families (snes_, ksp_, pc_) are allowed only when the chosen stepper owns a
# solver: see OptionReader.check_left.
PETSC_GENERAL_OPTIONS = frozenset((
    "options_file", "options_file_yaml", "options_left", "options_monitor", "options_view",
    "options_monitor_cancel", "log_view", "log_view_memory", "log_view_gpu_time", "log_all",
    "log_trace", "log_exclude", "log_sync", "log_mpe", "log_perfstubs", "info",
    "info_exclude", "malloc_debug", "malloc_dump", "malloc_view", "malloc_test",
    "malloc_coalesce", "malloc_hbw", "malloc_requested_size", "memory_view",
    "memory_view_stack", "objects_dump", "on_error_abort", "on_error_attach_debugger",
    "on_error_emacs", "on_error_mpiabort", "no_signal_handler", "fp_trap", "fp_trap_off",
    "check_pointer_intensity", "start_in_debugger", "stop_for_debugger", "debugger_ranks",
    "debugger_pause", "debugger_nodes", "skip_petscrc", "history", "use_gpu_aware_mpi",
    "petsc_ci", "mpi_linear_solver_server", "viewer_binary_skip_info", "help", "version",
))
PETSC_SOLVER_PREFIXES = ("snes_", "ksp_", "pc_", "mat_", "sub_", "mg_", "fieldsplit_",
                         "redundant_")


@dataclass(frozen=True)
class Option:
    """One declared option: ``-<name>`` of ``kind`` real|int|bool|string|choice|reals."""

    name: str
    kind: str
    default: object
    help: str
    choices: tuple = ()
    minimum: float | None = None
    maximum: float | None = None
    strict_min: bool = False
    strict_max: bool = False

    def allowed(self) -> str:
        if self.kind == "choice":
            return "allowed: " + "|".join(self.choices)
        if self.kind == "bool":
            return "allowed: true|false"
        lo = "" if self.minimum is None else f"{'>' if self.strict_min else '>='} {self.minimum}"
        hi = "" if self.maximum is None else f"{'<' if self.strict_max else '<='} {self.maximum}"
        rng = " and ".join(s for s in (lo, hi) if s)
        what = {"real": "a real number", "int": "an integer", "string": "a string",
                "reals": "a comma-separated list of real numbers"}[self.kind]
        return f"allowed: {what}" + (f" {rng}" if rng else "")


def parse_value(opt: Option, raw: str):
    """Convert the raw string of the options database to ``opt.kind`` or raise."""
    bad = OptionError(opt.name, raw, opt.allowed())
    try:
        if opt.kind == "real":
            val = float(raw)
        elif opt.kind == "int":
            f = float(raw)
            if not f.is_integer():
                raise bad
            val = int(f)
        elif opt.kind == "bool":
            low = raw.strip().lower()
            if low in ("", "1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise bad
        elif opt.kind == "choice":
            if raw not in opt.choices:
                raise bad
            return raw
        elif opt.kind == "string":
            if raw == "":
                raise bad
            return raw
        elif opt.kind == "reals":
            val = tuple(float(s) for s in raw.replace(" ", "").split(",") if s != "")
            if not val or not all(math.isfinite(v) for v in val):
                raise bad
            return val
        else:  # pragma: no cover - a declaration bug, not user input
            raise ValueError(f"unknown option kind {opt.kind}")
    except ValueError:
        raise bad from None
    if not math.isfinite(val):
        raise bad
    if opt.minimum is not None and (val < opt.minimum or (opt.strict_min and val == opt.minimum)):
        raise bad
    if opt.maximum is not None and (val > opt.maximum or (opt.strict_max and val == opt.maximum)):
        raise bad
    return val


@dataclass
class OptionReader:
    """Reads declared options from a PETSc options database and tracks what was used."""

    database: object  # PETSc.Options()
    declared: dict = field(default_factory=dict)
    used: set = field(default_factory=set)
    prefixes: set = field(default_factory=lambda: {"mpm_"})
    solver_allowed: bool = False
    # the options of the plugins this run skips: a set, or a function giving it (the
    # catalog imports every plugin: 0.2 s, paid only when some option was left unread)
    elsewhere: object = field(default_factory=set)
    # in a run of stages (petscmpm.stages): "early" stages refuse only unknown names, the
    # "last" refuses what no stage read; None: a single run
    stage_mode: str | None = None
    base_dir: str = ""  # directory of the (last) -options_file: relative paths start there
    startup: dict = field(default_factory=dict)  # start-up phases [s] (petscmpm.__main__)

    @property
    def known_elsewhere(self) -> set:
        if callable(self.elsewhere):
            self.elsewhere = self.elsewhere()
        return self.elsewhere

    def declare(self, *opts: Option) -> None:
        for o in opts:
            self.declared[o.name] = o

    def add_prefix(self, prefix: str) -> None:
        self.prefixes.add(prefix)

    def get(self, name: str):
        """Value of declared option ``name``: the database's, validated, or the default."""
        opt = self.declared[name]
        self.used.add(name)
        if not self.database.hasName(name):
            return opt.default
        raw = self.database.getString(name, "")
        return parse_value(opt, "" if raw is None else raw)

    def is_set(self, name: str) -> bool:
        self.used.add(name)
        return bool(self.database.hasName(name))

    def check_left(self) -> None:
        """Refuse options that nothing read: unknown names, or options this run does not
        use — all of them in one line."""
        early = self.stage_mode == "early"
        problems = []
        for name, raw in sorted(self.database.getAll().items()):
            if name in self.used or name in PETSC_GENERAL_OPTIONS:
                continue
            shown = f"-{name}" + (f" {raw}" if raw not in (None, "") else "")
            if any(name.startswith(p) for p in self.prefixes):
                if name in self.declared or name in self.known_elsewhere \
                        or self._another_materials(name):
                    if not early:  # else a later stage may read it
                        problems.append(f"option {shown}: not used by this run (another "
                                        "choice of method or case makes it meaningful)")
                    continue
                problems.append(f"option {shown}: unknown option{self._suggest(name)}")
                continue
            if name.startswith(PETSC_SOLVER_PREFIXES):
                if not (self.solver_allowed or early):
                    problems.append(f"option {shown}: not used by this run (the chosen "
                                    "stepper has no SNES/KSP solver)")
                continue
            problems.append(f"option {shown}: unknown option{self._suggest(name)}")
        if problems:
            raise UserError("; ".join(problems) + " (see -help)")

    def _suggest(self, name):
        """'; did you mean -X?' for the nearest known name, if one is near."""
        import difflib

        names = set(self.declared) | set(self.known_elsewhere) | PETSC_GENERAL_OPTIONS
        near = difflib.get_close_matches(name, sorted(names), n=1, cutoff=0.75)
        return f"; did you mean -{near[0]}?" if near else ""

    def _another_materials(self, name):
        """-body_NAME_X where -mpm_X is a parameter of some material (another body's or
        another stage's choice of material would read it)."""
        if not name.startswith("body_"):
            return False
        rest = name[5:].split("_", 1)
        return len(rest) == 2 and "mpm_" + rest[1] in self.known_elsewhere

    def help_text(self) -> str:
        lines = ["petscmpm options (value: default; meaning):"]
        for name in sorted(self.declared):
            o = self.declared[name]
            d = o.default
            if isinstance(d, tuple):
                d = ",".join(repr(v) for v in d)
            lines.append(f"  -{name} <{d}>  {o.help}  [{o.allowed()}]")
        return "\n".join(lines)


class PrefixedReader:
    """The options of one body seen by a plugin that asks for its ``mpm_`` names: an option
    declared as ``mpm_X`` is declared and read as ``<prefix>X`` (``-body_clay_E`` for the
    clay's ``mpm_E``).  Everything else goes to the reader it wraps."""

    def __init__(self, reader, prefix):
        self.reader = reader
        self.prefix = prefix
        self.names = {}  # mpm_ name -> prefixed name

    def _map(self, name):
        return self.prefix + name.removeprefix("mpm_")

    def declare(self, *opts):
        from dataclasses import replace

        for o in opts:
            mapped = self._map(o.name)
            self.names[o.name] = mapped
            self.reader.declare(replace(o, name=mapped))

    def get(self, name):
        return self.reader.get(self.names.get(name, self._map(name)))

    def is_set(self, name):
        return self.reader.is_set(self.names.get(name, self._map(name)))

    def __getattr__(self, attr):
        return getattr(self.reader, attr)
