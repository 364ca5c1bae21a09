"""Operators by name, Mitsuba-style: a manifest's ``op: direct`` picks the class registered as 'direct'.

An op's module registers it on its last line, ``register("direct")(Direct)`` (or with
``@register`` on the class, as plugins do). The builtin ops are discovered, not listed: the first
``get_op``/``op_names`` imports every module of the ``lightnet.lighting`` tree, so a new file there
is an op as soon as it registers one (docs/architecture.md, "Adding an op"). Discovery imports
every module of the tree: a module that needs something heavy that not every render needs (scipy)
imports it inside the function that uses it. Ops from elsewhere register when their module is
imported (``lightnet serve --import``, a test's import).
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from ..errors import LightnetError
from .facade import LightOp

_OPS: dict[str, type[LightOp]] = {}
_discovered = False


def register(name: str):
    """``register("name")(cls)``: the op a manifest's ``op: name`` makes; the last line of its module."""
    def deco(cls: type[LightOp]) -> type[LightOp]:
        _OPS[name] = cls
        cls.OP_NAME = name
        return cls
    return deco


def get_op(name: str) -> type[LightOp] | None:
    """The class registered as ``name``, None for a name nothing registered."""
    _load_builtin()
    return _OPS.get(name)


def op_names() -> list[str]:
    """Every registered op's name, sorted: the builtins and whatever plugins were imported."""
    _load_builtin()
    return sorted(_OPS)


def builtin_modules() -> list[str]:
    """Every module of the ``lightnet.lighting`` tree, by name, sorted: the folders' ``*.py`` files.

    A walk of the folders rather than ``pkgutil.walk_packages``: the lighting packages are
    namespace packages (no ``__init__.py``), which pkgutil does not descend into.
    """
    names: set[str] = set()
    for root in sys.modules[__package__].__path__:
        base = Path(root)
        for f in base.rglob("*.py"):
            parts = f.relative_to(base).with_suffix("").parts
            if all(p.isidentifier() for p in parts):   # skips __pycache__ copies, editor leftovers
                names.add(".".join((__package__,) + (parts[:-1] if parts[-1] == "__init__" else parts)))
    return sorted(names)


def _load_builtin() -> None:
    # Imported on first use, not at module top, so that the registry has no import cycle with the
    # ops. A module that fails to import is a broken installation, never an "unknown op": say which
    # and why (and try again next time rather than serve a partial registry).
    global _discovered
    if _discovered:
        return
    for module in builtin_modules():
        try:
            importlib.import_module(module)
        except Exception as exc:  # noqa: BLE001 - a SyntaxError or a missing dependency alike
            raise LightnetError(f"the lighting module {module} failed to import: {type(exc).__name__}: {exc}") from exc
    _discovered = True
