"""The compiled-kernel cache keyed by the content of every kernel source, not one file's.

numba caches a kernel beside its source (or under NUMBA_CACHE_DIR) and checks it against a hash of
that one file. Our kernels inline helpers from other files (``sampling/jit.py``'s streams and
warps, the BSDF and hit kernels) and freeze module constants (material codes, limits) at compile
time, so an edit to a helper or a constant left every kernel that uses it stale: a wrong picture
from a correct source. This locator keeps numba's places for the cache files but stamps each with
a digest of all the sources kernels are built from (the folders in ``KERNEL_FOLDERS``), so any edit
there recompiles, and a file's modification time never matters (a checkout, a copy into an image
or a wheel install keep their caches valid as long as the bytes are the same).

``install()`` puts the locator first in numba's list; ``sampling/jit.py`` calls it before any
kernel is defined. Functions outside the lightnet package are left to numba's own locators.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
# Where kernels and what they inline or freeze live. Editing a file elsewhere (the CLI, the cluster)
# keeps the cache; editing one of these recompiles every kernel once.
KERNEL_FOLDERS = ("sampling", "geometry", "scene", "lighting", "render")


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """sha256 over the relative paths and bytes of every .py file in ``KERNEL_FOLDERS``."""
    h = hashlib.sha256()
    for folder in KERNEL_FOLDERS:
        for path in sorted((PACKAGE / folder).rglob("*.py")):
            h.update(str(path.relative_to(PACKAGE)).encode() + b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def _locator_class():
    from numba.core import caching, config

    class ContentKeyedLocator(caching._CacheLocator):
        """numba's in-tree or NUMBA_CACHE_DIR place, stamped with ``source_digest()``."""

        def __init__(self, py_func, py_file: str):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            if config.CACHE_DIR:
                self._cache_path = os.path.join(config.CACHE_DIR, self.get_suitable_cache_subpath(py_file))
            else:
                self._cache_path = os.path.join(os.path.dirname(py_file), "__pycache__")

        def get_cache_path(self) -> str:
            return self._cache_path

        def get_source_stamp(self):
            return ("lightnet-kernels", source_digest())

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                inside = Path(py_file).resolve().is_relative_to(PACKAGE)
            except (OSError, ValueError):
                return None
            if not inside:
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:   # not writable (a read-only site-packages): the user's cache folder
                base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
                self._cache_path = os.path.join(base, "lightnet", "kernels", self.get_suitable_cache_subpath(py_file))
                try:
                    self.ensure_cache_path()
                except OSError:
                    return None   # nowhere to write: numba's own locators (or no cache)
            return self

    return ContentKeyedLocator


_installed = False


def install() -> bool:
    """Put the content-keyed locator first in numba's list (once); False where this numba has no
    such list (then numba's own per-file stamps apply)."""
    global _installed
    if _installed:
        return True
    try:
        from numba.core import caching
        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl   # renamed across numba versions
        classes = impl._locator_classes
    except (ImportError, AttributeError):
        return False
    classes.insert(0, _locator_class())
    _installed = True
    return True
