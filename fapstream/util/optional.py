"""Optional dependencies, imported in one way: an error with the install command when the feature is used.

The live server (aiohttp), speech synthesis and recognition (espeak-ng, PocketSphinx) and the dask executor are
extras of the package (``pip install 'fapstream[live]'``). :func:`require` imports such a module where a feature
starts; :func:`optional` is for a module that code names at import time: it gives the module, or a stand-in that
raises the same error once anything of it is used (as trimesh's and nibabel's ``optional_package`` do), so that
importing fapstream never needs an extra.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import MissingDependency
from .text import one_line


def install_hint(extra: str) -> str:
    """The command that installs an extra: ``pip install 'fapstream[live]'``."""
    return f"pip install 'fapstream[{extra}]'"


def require(module: str, extra: str, feature: str, name: str | None = None) -> ModuleType:
    """The imported ``module``; MissingDependency naming the ``feature`` that needs it (``name``: how to call the
    package, the module's name by default) and the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise _missing(module, extra, feature, name, e) from None


def optional(module: str, extra: str, feature: str, name: str | None = None) -> ModuleType | Missing:
    """The imported ``module``, or a :class:`Missing` stand-in that raises MissingDependency when it is used."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        return Missing(str(_missing(module, extra, feature, name, e)))


class Missing:
    """Stands in for a module that is not installed: false, and any use of it raises MissingDependency."""

    def __init__(self, message: str):
        self._message = message

    def __bool__(self) -> bool:
        return False

    def __getattr__(self, attr: str):
        if attr.startswith("__"):  # introspection (copy, pickle, inspect) asks for these: it gets the usual answer
            raise AttributeError(attr)
        raise MissingDependency(self._message)

    def __call__(self, *args, **kwargs):
        raise MissingDependency(self._message)


def _missing(module: str, extra: str, feature: str, name: str | None, cause: ImportError) -> MissingDependency:
    shown = name or module
    missing = getattr(cause, "name", None)
    if missing is None or module == missing or module.startswith(missing + "."):
        why = "which is not installed"
    else:  # the package is there but something it imports is not
        why = f"which cannot be imported ({one_line(cause, 160)})"
    return MissingDependency(f"{feature} needs {shown}, {why}: {install_hint(extra)}")
