"""Lengths in op params, so that a manifest means the same thing at any scene unit.

A length is written either relative to the scene, ``{scene: 0.015}`` (a fraction of the diagonal
of the scene's bounding box, ``Scene.extent``), or in world units, ``{world: 0.05}``; a bare
number is a world length too (what manifests wrote before the relative form existed). A photon
map's radius may also be derived from its photon density, ``{photons: 1.5}``: 1.5 times the
median distance that holds k photons around the stored photons (resolved by the map itself). Presets and
defaults use the relative form: a scene modelled in millimetres then gets the same search radii,
relative to its size, as the same scene in metres.
"""

from __future__ import annotations

import math
from typing import Any

SCENE, WORLD, PHOTONS = "scene", "world", "photons"
UNITS = (SCENE, WORLD)
LENGTH_TYPES = (float, dict)   # a bare int passes as a float (manifest type check)


def scene_length(fraction: float) -> dict[str, float]:
    """The relative form: ``fraction`` of the scene's bounding-box diagonal."""
    return {SCENE: float(fraction)}


def length_error(v: Any, allow_photons: bool = False) -> str | None:
    """Why ``v`` is not a positive length (bare number, {scene: f}, {world: x}, and with
    ``allow_photons`` {photons: c}), or None."""
    if isinstance(v, dict):
        units = UNITS + ((PHOTONS,) if allow_photons else ())
        if len(v) != 1 or next(iter(v)) not in units:
            return ("a length is a number (world units), {scene: f} (fraction of the scene's diagonal)"
                    + (", {photons: c} (c times the radius holding k photons)" if allow_photons else "")
                    + f" or {{world: x}}; got {v!r}")
        unit, x = next(iter(v.items()))
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return f"{unit}: expected a number, got {type(x).__name__} {x!r}"
        v = x
        where = f"{unit}: "
    else:
        where = ""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return f"expected a number or {{scene: f}} / {{world: x}}, got {type(v).__name__} {v!r}"
    if not math.isfinite(v):
        return f"{where}must be a finite number, got {v}"
    if v <= 0:
        return f"{where}must be > 0, got {v!r}"
    return None


def length_check(allow_photons: bool = False):
    """A Param check for a positive length."""
    return lambda v: length_error(v, allow_photons)


def density_factor(v: Any) -> float | None:
    """c of a {photons: c} length, else None."""
    if isinstance(v, dict) and len(v) == 1 and PHOTONS in v:
        return float(v[PHOTONS])
    return None


def resolve_length(v: Any, scene) -> float:
    """The length in world units: a fraction of ``scene.extent`` for {scene: f}, else as given."""
    err = length_error(v)
    if err:
        raise ValueError(err)
    if isinstance(v, dict):
        unit, x = next(iter(v.items()))
        return float(x) * float(scene.extent) if unit == SCENE else float(x)
    return float(v)


def describe_length(world: float, scene) -> str:
    """A resolved length for messages: ``0.052 world units (1.5 % of the scene's diagonal)``."""
    return f"{world:.4g} world units ({100 * world / float(scene.extent):.3g} % of the scene's diagonal)"
