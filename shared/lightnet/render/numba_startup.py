"""Loading cached kernels without numba's one-off registry set-up (a command-line start-up cost).

Before numba loads the first kernel from its cache it "refreshes" its CPU target: it imports some
forty modules of typing and lowering rules and installs their registries (0.25-0.35 s of CPU on
the project machine: a third of a 1-spp Cornell-box render's whole process). Rebuilding a cached
kernel needs none of that: only the runtime (NRT) and the code generator. Compiling does need the
registries, and numba's compiler refreshes the target itself before every compile, so a cache miss
still works. ``install()`` makes cache loads do only what they need; the CLI calls it before its
first kernel. Images are bit-identical (tests/test_startup.py). Set LIGHTNET_NUMBA_FULL_REFRESH=1
to keep numba's own behaviour.
"""

from __future__ import annotations

import time

from .. import settings

_installed = False
# Kernels loaded from the cache and the seconds spent, for ``lightnet render --verbose``.
stats = {"kernels": 0, "seconds": 0.0}
# Called at the first kernel the cache does not hold (the CLI prints "compiling kernels, first
# run only"); None: nothing is said.
on_first_compile = None


def install() -> bool:
    """Patch numba's cache loader (once); False (and nothing changed) where this numba's loader
    does not look as expected or the environment opts out."""
    global _installed
    if _installed:
        return True
    if settings.NUMBA_FULL_REFRESH.get():
        return False
    try:
        from numba.core import caching
        from numba.core.runtime import rtsys
    except ImportError:
        return False
    cache = getattr(caching, "Cache", None)
    if cache is None or not all(hasattr(cache, a) for a in ("load_overload", "_load_overload",
                                                            "_guard_against_spurious_io_errors")):
        return False

    def load_overload(self, sig, target_context):
        t0 = time.perf_counter()
        rtsys.initialize(target_context)      # what the rebuilt code links against
        try:
            with self._guard_against_spurious_io_errors():
                out = self._load_overload(sig, target_context)
        except Exception:  # noqa: BLE001 - a truncated or corrupted cache file (UnpicklingError,
            out = None     # EOFError, ...): compile the kernel again instead of ending the render
        stats["kernels"] += out is not None
        stats["seconds"] += time.perf_counter() - t0
        if out is None and not stats.get("compiled"):
            stats["compiled"] = 1      # a cold cache: numba compiles now (seconds), said once
            if on_first_compile is not None:
                on_first_compile()
        return out

    cache.load_overload = load_overload
    _installed = True
    return True
