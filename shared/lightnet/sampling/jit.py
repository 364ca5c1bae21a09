"""The counter-based stream and warps as scalar numba kernels: the one source of their arithmetic.

Kernels inline them per ray; ``rng`` and ``warp`` run them over arrays for numpy code, so jitted
and numpy code draw the same numbers for the same (key, index, dimension).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import kernel_cache

_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_ONE = np.uint64(1)
_INV53 = 1.0 / 9007199254740992.0

# Before the first kernel is defined: caches are stamped with every kernel source's content
# (kernel_cache.py), so a kernel inlining an edited helper is compiled again, not loaded stale.
kernel_cache.install()

# nogil: tile threads run kernels in parallel. The default (python) error model is kept on purpose:
# error_model="numpy" made a light-sampling kernel 15x slower (measured 50 ns against 3 ns a call).
# cache=True stores compiled code in __pycache__ (or NUMBA_CACHE_DIR), stamped by kernel_cache.py.
jit = numba.njit(cache=True, nogil=True)
# For helpers called per ray from other kernels: a non-inlined call passing a dozen arrays costs
# ~90 ns (measured in nee_rays: 123 ns a ray against 33 ns for the same arithmetic inline).
jit_inline = numba.njit(cache=True, nogil=True, inline="always")


@jit_inline
def mix64(x):
    x = x ^ (x >> np.uint64(30))
    x = x * _C1
    x = x ^ (x >> np.uint64(27))
    x = x * _C2
    return x ^ (x >> np.uint64(31))


@jit_inline
def stream_base(key, index):
    """The per-(key, index) half of the hash; hoisted out of loops over dimensions."""
    return mix64(index ^ key)


@jit_inline
def uniform_at(base, dim):
    """rng.uniform(key, index, dim) given base = stream_base(key, index)."""
    h = mix64(base + (np.uint64(dim) + _ONE) * _GOLDEN)
    return np.float64(h >> np.uint64(11)) * _INV53


@jit_inline
def tangents(nx, ny, nz):
    """Tangents t, s completing unit normal n to an orthonormal frame (Duff et al. 2017, branchless)."""
    sign = 1.0 if nz >= 0.0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    return 1.0 + sign * nx * nx * a, sign * b, -sign * nx, b, sign + ny * ny * a, -ny


@jit_inline
def frame_to_world(lx, ly, lz, nx, ny, nz):
    """Local (x, y, z) in the frame (t, s, n) of unit normal n, to world."""
    tx, ty, tz, sx, sy, sz = tangents(nx, ny, nz)
    return (tx * lx + sx * ly + nx * lz, ty * lx + sy * ly + ny * lz, tz * lx + sz * ly + nz * lz)


@jit_inline
def cosine_local(u1, u2):
    """A local direction (x, y, z) with pdf cos(theta)/pi, z along the normal."""
    r = math.sqrt(u1)
    phi = 2.0 * math.pi * u2
    return r * math.cos(phi), r * math.sin(phi), math.sqrt(max(0.0, 1.0 - u1))


@jit_inline
def sphere_dir(u1, u2):
    """A direction (x, y, z) uniform over the unit sphere."""
    z = 1.0 - 2.0 * u1
    r = math.sqrt(max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * u2
    return r * math.cos(phi), r * math.sin(phi), z


@jit_inline
def cosine_dir(u1, u2, nx, ny, nz):
    lx, ly, lz = cosine_local(u1, u2)
    return frame_to_world(lx, ly, lz, nx, ny, nz)
