"""The two-sided wrapper (Mitsuba's ``twosided`` with one nested BSDF): the back side draws as the
front. Applied by ``dispatch`` to every reflecting kind whose row has TWOSIDED set: directions
below the surface are mirrored to the front before the nested kernel runs (and a sampled one
mirrored back). Dielectrics have two sides of their own and ignore the flag."""

from __future__ import annotations

from ...sampling.jit import jit_inline
from .kinds import DIELECTRIC, ROUGHDIELECTRIC, TWOSIDED


@jit_inline
def flips(kind, p, woz):
    """True where the directions must be mirrored to the front: a two-sided row seen from behind."""
    return woz < 0.0 and p[TWOSIDED] > 0.5 and kind != DIELECTRIC and kind != ROUGHDIELECTRIC
