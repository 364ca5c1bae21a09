"""Mitsuba 3 on the reference Cornell box, for side-by-side benchmarks (optional: never a runtime dependency).

The scene is Mitsuba's own ``cornell_box()`` with a box filter, exactly how ../shared/reference was made.
"""

from __future__ import annotations

import os
import time

import numpy as np

LLVM_DEFAULT = "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"


def available_variants() -> list[str]:
    """Variants that load here, fastest first; empty when mitsuba is not installed."""
    try:
        import mitsuba as mi
    except ImportError:
        return []
    if "DRJIT_LIBLLVM_PATH" not in os.environ and os.path.exists(LLVM_DEFAULT):
        os.environ["DRJIT_LIBLLVM_PATH"] = LLVM_DEFAULT
    out = []
    for v in ("llvm_ad_rgb", "scalar_rgb"):
        try:
            mi.set_variant(v)
            out.append(v)
        except Exception:  # a variant whose backend (LLVM) is missing fails to load
            pass
    return out


def render(variant: str, spp: int, max_depth: int = -1, seed: int = 0, warmup: bool = True) -> tuple[np.ndarray, float]:
    """The image (H, W, 3) and the wall seconds of one render at ``spp`` (JIT warm-up excluded)."""
    img, wall, _ = render_timed(variant, spp, max_depth, seed, warmup)
    return img, wall


def render_timed(variant: str, spp: int, max_depth: int = -1, seed: int = 0,
                 warmup: bool = True) -> tuple[np.ndarray, float, float]:
    """As ``render``, plus the CPU seconds (all threads) of the timed render alone."""
    import mitsuba as mi
    mi.set_variant(variant)
    d = mi.cornell_box()
    d["sensor"]["film"]["rfilter"] = {"type": "box"}
    d["integrator"] = {"type": "path", "max_depth": max_depth}
    scene = mi.load_dict(d)
    if warmup:
        np.asarray(mi.render(scene, spp=min(spp, 4), seed=seed + 1000))
    t, c = time.perf_counter(), time.process_time()
    img = np.asarray(mi.render(scene, spp=spp, seed=seed), dtype=np.float64)
    return img[..., :3], time.perf_counter() - t, time.process_time() - c
