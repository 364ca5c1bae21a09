"""The compiled-kernel cache is keyed by the content of every kernel source (sampling/kernel_cache.py).

Each case runs a copy of the package in a subprocess with its own NUMBA_CACHE_DIR, so the checkout's
cache is never touched: editing a helper that a kernel in another file inlines must change what the
cached kernel computes (numba's own per-file stamp kept the stale kernel), and touching a file
without changing its bytes must not recompile anything.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1] / "shared"
# rng._uniforms (rng.py) inlines stream_base and uniform_at from jit.py.
PROBE = """
import json
from lightnet.render import numba_startup
numba_startup.install()
import numpy as np
from lightnet.sampling import rng
v = rng.uniforms(np.uint64(7), np.arange(4, dtype=np.uint64), 0, 2)
print(json.dumps({"v": v.ravel().tolist(), "compiled": bool(numba_startup.stats.get("compiled"))}))
"""


@pytest.fixture
def package_copy(tmp_path):
    dst = tmp_path / "src"
    shutil.copytree(SHARED / "lightnet", dst / "lightnet", ignore=shutil.ignore_patterns("__pycache__", "*.nb?"))
    return dst


def _probe(src: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src), "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_editing_an_inlined_helper_recompiles_the_kernels_that_use_it(package_copy, tmp_path):
    cache = tmp_path / "cache"
    first = _probe(package_copy, cache)
    assert first["compiled"], "an empty cache must compile"
    again = _probe(package_copy, cache)
    assert not again["compiled"] and again["v"] == first["v"], "a warm cache loads the same kernel"
    jit = package_copy / "lightnet" / "sampling" / "jit.py"
    src = jit.read_text()
    assert "_GOLDEN = np.uint64(0x9E3779B97F4A7C15)" in src
    jit.write_text(src.replace("_GOLDEN = np.uint64(0x9E3779B97F4A7C15)", "_GOLDEN = np.uint64(0x9E3779B97F4A7C17)"))
    edited = _probe(package_copy, cache)
    # rng.py's own bytes did not change: numba's per-file stamp would load the stale kernel
    assert edited["compiled"] and edited["v"] != first["v"]


def test_a_new_modification_time_alone_recompiles_nothing(package_copy, tmp_path):
    cache = tmp_path / "cache"
    _probe(package_copy, cache)
    later = time.time() + 100
    for p in (package_copy / "lightnet").rglob("*.py"):
        os.utime(p, (later, later))
    assert not _probe(package_copy, cache)["compiled"]
