"""The package's optional parts and the extras that install them (``pyproject.toml``):
``viewer`` (meshcat, tornado, Pillow: ``dmocc view``, ``export-html``, ``report``),
``cluster`` (Dask's distributed: ``run-study --scheduler``) and ``parquet`` (pyarrow: the
studies' ``catalogue.parquet``). ``pip install 'dmocc-hand[all]'`` installs all three."""

from __future__ import annotations

import importlib
from types import ModuleType

EXTRAS = {"meshcat": "viewer", "tornado": "viewer", "PIL": "viewer", "distributed": "cluster", "pyarrow": "parquet"}


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def require(module: str, purpose: str) -> ModuleType:
    """``module`` (of an optional dependency), imported; else :class:`MissingExtra` saying
    what needs it and which extra installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        top = module.split(".")[0]
        extra = EXTRAS[top]
        raise MissingExtra(f"{purpose} needs {top}, which the '{extra}' extra installs: "
                           f"pip install 'dmocc-hand[{extra}]'") from None


def available(module: str) -> bool:
    """Whether an optional dependency can be imported."""
    try:
        importlib.import_module(module)
        return True
    except ImportError:
        return False
