"""What each spatial dimension supports, and the one-line errors for what it does not.

Every plugin class (shape, material, stepper, case) states the ``-mpm_dim`` values it runs
in as ``dims`` (default (1, 2): the code was 2D before 3D came).  In 3D the run's other
features are checked here too, before any particle exists: a feature whose kernels are
plane-only is refused by name, with what 3D offers instead.
"""

from __future__ import annotations

from petscmpm.errors import UserError

LEGACY_DIMS = (1, 2)

# run features whose kernels are written for 1D/2D only: option -> the values 3D allows
PLANE_ONLY = {
    "mpm_antilocking": ("none",),
    "mpm_projection": ("lumped", "gradient"),
    "mpm_filter": ("none",),
    "mpm_twophase": ("none",),
    "mpm_geometry": ("plane",),
    "mpm_implicit_frame": ("updated",),
}


def dims_of(plugin) -> tuple:
    """The dimensions a plugin class runs in."""
    return tuple(getattr(plugin, "dims", LEGACY_DIMS))


def require(registry, kind, option, name, plugin, dim):
    """A one-line error if ``plugin`` (chosen by ``-option name``) does not run in ``dim``,
    naming the plugins of its kind that do."""
    if dim in dims_of(plugin):
        return
    able = []
    for other in registry.names(kind):
        try:
            if dim in dims_of(registry.get(kind, other, option)):
                able.append(other)
        except UserError:  # a broken third-party plugin is not offered
            continue
    raise UserError(f"option -{option}: value '{name}' is not allowed with -mpm_dim {dim}; "
                    f"{kind} in {dim}D: {'|'.join(able) or 'none'}")


def check_features(reader, dim, bcs):
    """Refuse the plane-only features of this run in 3D (one line, naming the option).
    ``bcs``: face -> kind (a tuple for frictional walls)."""
    if dim != 3:
        return
    db = reader.database
    for option, allowed in PLANE_ONLY.items():
        value = db.getString(option, "") if db.hasName(option) else ""
        if value and value not in allowed:
            raise UserError(f"option -{option}: value '{value}' is not allowed with -mpm_dim "
                            f"3; 3D supports {'|'.join(allowed)}")
    for face, kind in sorted(bcs.items()):
        if isinstance(kind, tuple):
            raise UserError(f"option -mpm_bc_{face}: value 'friction:{kind[1]:g}' is not "
                            "allowed with -mpm_dim 3; 3D faces: free|roller|fixed")
