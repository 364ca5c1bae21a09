"""Operators by name, Mitsuba-style: a manifest's ``op: direct`` picks the class registered as 'direct'."""

from __future__ import annotations

from .facade import LightOp

_OPS: dict[str, type[LightOp]] = {}


def register(name: str):
    def deco(cls: type[LightOp]) -> type[LightOp]:
        _OPS[name] = cls
        cls.OP_NAME = name
        return cls
    return deco


def get_op(name: str) -> type[LightOp] | None:
    _load_builtin()
    return _OPS.get(name)


def op_names() -> list[str]:
    _load_builtin()
    return sorted(_OPS)


def _load_builtin() -> None:
    # Imported here, not at module top, so that the registry has no import cycle with the ops.
    from . import combine, direct, pathtrace  # noqa: F401
    try:
        from . import photonmap  # noqa: F401
    except ImportError:
        pass
    try:
        from . import irradiance_gradients  # noqa: F401
    except ImportError:
        pass
