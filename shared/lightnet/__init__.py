"""lightnet: a renderer whose lighting is a network of LightOps.

The Python API (docs/python-api.md)::

    import lightnet
    image = lightnet.render("scene.yaml", network="pathtrace", spp=16)   # numpy (H, W, 3)
    scene = lightnet.load_scene({"camera": ..., "shapes": [...]})         # a path or a dict

``import lightnet`` stays light: the API's module (and numpy, numba, Embree) loads on first use.
"""

from __future__ import annotations

import sys
import types

# (no `typing` import: it costs more than the rest of this module)

__version__ = "0.1.0"

# name -> the module of lightnet that defines it, imported on first access (PEP 562)
_API = {"load_scene": "api", "load_network": "api", "LightnetError": "errors", "ValidationError": "errors"}
__all__ = ["__version__", "render", *_API]


class _CallableRender(types.ModuleType):
    """The ``lightnet.render`` package (the renderer) is also the API's ``render`` function, as
    ``mi.render`` is Mitsuba's: ``lightnet.render(scene, ...)`` calls ``lightnet.api.render`` and
    ``lightnet.render.Renderer`` stays the renderer class (one name, two uses, no import broken)."""

    def __call__(self, *args: object, **kwargs: object):
        from .api import render

        return render(*args, **kwargs)


class _Package(types.ModuleType):
    """This package's module: the import system sets ``lightnet.render`` to the subpackage when it
    loads; that subpackage is made callable then, whoever imported it first."""

    def __setattr__(self, name: str, value: object) -> None:
        if name == "render" and type(value) is types.ModuleType:
            value.__class__ = _CallableRender
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> object:
    import importlib

    if name == "render":
        return importlib.import_module(".render", __name__)  # callable: _Package.__setattr__
    if name in _API:
        value = getattr(importlib.import_module(f".{_API[name]}", __name__), name)
        globals()[name] = value  # later lookups skip this function
        return value
    raise AttributeError(f"module 'lightnet' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
