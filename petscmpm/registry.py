"""Name -> plugin tables for shapes, materials, steppers and cases.

Built-in plugins are listed by functions (no module-level mutable state); third-party
packages add their own through importlib entry points in the groups ``petscmpm.shapes``,
``petscmpm.materials``, ``petscmpm.steppers`` and ``petscmpm.cases``.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import entry_points

from petscmpm.errors import OptionError

KINDS = ("shapes", "materials", "steppers", "cases")


def _builtin(kind: str) -> dict:
    """Built-in plugins as 'module:attribute' strings, imported only when chosen."""
    return {
        "shapes": {
            "linear": "petscmpm.shapes.linear:LinearShape",
            "ugimp": "petscmpm.shapes.gimp:UGIMPShape",
            "cpgimp": "petscmpm.shapes.cpgimp:CPGIMPShape",
            "cpgimp_stretch": "petscmpm.shapes.cpgimp:CPGIMPStretchShape",
            "cpdi1": "petscmpm.shapes.cpdi:CPDI1Shape",
            "cpdi2": "petscmpm.shapes.cpdi:CPDI2Shape",
            "ddmp": "petscmpm.shapes.ddmp:DDMPShape",
            "bspline2": "petscmpm.shapes.bspline:BSpline2Shape",
            "bspline3": "petscmpm.shapes.bspline:BSpline3Shape",
        },
        "materials": {
            "linear_elastic": "petscmpm.materials.linear_elastic:LinearElastic",
            "neo_hookean": "petscmpm.materials.neo_hookean:NeoHookean",
            "tresca": "petscmpm.materials.tresca:Tresca",
            "mohr_coulomb": "petscmpm.materials.mohr_coulomb:MohrCoulomb",
        },
        "steppers": {
            "explicit": "petscmpm.steppers.explicit:ExplicitStepper",
            "genalpha": "petscmpm.steppers.explicit:GenAlphaStepper",
            "implicit": "petscmpm.steppers.implicit:ImplicitStepper",
        },
        "cases": {"scene": "petscmpm.scene:Scene", "footing": "petscmpm.footing:Footing",
                  "consolidation": "petscmpm.consolidation:Consolidation",
                  "fall_cone": "petscmpm.fall_cone:FallCone",
                  "quickness": "petscmpm.quickness:Quickness",
                  "landslide": "petscmpm.landslide:Landslide",
                  "collapse": "petscmpm.collapse:Collapse"},
    }[kind]


def _load(target: str):
    module, _, attr = target.partition(":")
    return getattr(import_module(module), attr)


class Registry:
    """A snapshot of the available plugins of every kind, built-ins plus entry points."""

    def __init__(self):
        self._tables = {}
        found = entry_points()  # one scan of the installed packages for all four groups
        for kind in KINDS:
            table = {name: target for name, target in _builtin(kind).items()}
            for ep in found.select(group=f"petscmpm.{kind}"):
                table.setdefault(ep.name, ep)
            self._tables[kind] = table

    def names(self, kind: str) -> tuple:
        return tuple(sorted(self._tables[kind]))

    def get(self, kind: str, name: str, option: str):
        """The plugin class called ``name``; an unknown name is an error naming ``option``."""
        table = self._tables[kind]
        if name not in table:
            raise OptionError(option, name, "allowed: " + "|".join(sorted(table)))
        target = table[name]
        try:
            return target.load() if hasattr(target, "load") else _load(target)
        except Exception as err:  # a broken third-party package: one line, when chosen
            where = getattr(target, "value", target)
            raise OptionError(option, name, f"its plugin {where} cannot be loaded "
                              f"({type(err).__name__}: {err})") from None
