"""Operators by name, Mitsuba-style: a manifest's ``op: direct`` picks the class registered as 'direct'."""

from __future__ import annotations

import importlib

from ..errors import LightnetError
from .facade import LightOp

_OPS: dict[str, type[LightOp]] = {}


def register(name: str):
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
    _load_builtin()
    return sorted(_OPS)


BUILTIN_MODULES = ("combine", "direct", "pathtrace", "photons.photonmap", "irradiance.gradients")


def _load_builtin() -> None:
    # Imported here, not at module top, so that the registry has no import cycle with the ops. A
    # module that fails to import is a broken installation, never an "unknown op": say which and why.
    for module in BUILTIN_MODULES:
        try:
            importlib.import_module(f"{__package__}.{module}")
        except ImportError as exc:
            raise LightnetError(f"the op module {__package__}.{module} failed to import: "
                                f"{type(exc).__name__}: {exc}") from exc
