"""Deprecated module paths of invstat 0.1 (the flat layout), kept as aliases of their new homes.

``import invstat.formulation`` still works but warns (``DeprecationWarning``) and returns
:mod:`invstat.problem.formulation`. New code imports from ``invstat`` itself (the public
interface) or from the layered modules listed in ``docs/architecture.md``.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType

__all__ = ["MOVED", "install"]

#: Old module path -> new module path.
MOVED: dict[str, str] = {
    "invstat.plan": "invstat.statics.plan",
    "invstat.criterion": "invstat.problem.criterion",
    "invstat.registry": "invstat.problem.registry",
    "invstat.formulation": "invstat.problem.formulation",
    "invstat.backends": "invstat.problem.backends",
    "invstat.optimise": "invstat.problem.compiled_optimisation",
    "invstat.sensitivity_opt": "invstat.derivatives.optimisation",
    "invstat.study": "invstat.studies.bsso",
    "invstat.report": "invstat.output.console",
    "invstat.plot": "invstat.output.figures",
    "invstat.view": "invstat.output.pictures",
    "invstat.commands": "invstat.cli.commands",
    # split by job in the one-path refactor
    "invstat.problem.optimise": "invstat.problem.compiled_optimisation",
}


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, new: str):
        self.new = new

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(f"{spec.name} is deprecated; import {self.new} (or the name from "
                      "invstat itself) instead", DeprecationWarning, stacklevel=6)
        return importlib.import_module(self.new)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module is the new one, already executed."""


class _AliasFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        for old, new in MOVED.items():
            if fullname == old or fullname.startswith(old + "."):
                target_name = new + fullname[len(old):]
                return importlib.machinery.ModuleSpec(fullname, _AliasLoader(target_name))
        return None


def install() -> None:
    """Put the alias finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _AliasFinder) for f in sys.meta_path):
        sys.meta_path.append(_AliasFinder())
