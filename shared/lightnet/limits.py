"""The limits on what lightnet accepts from users, each overridable from the environment.

They exist so that a hostile or mistaken input ends in a clear error within seconds instead of
exhausting memory: file sizes, YAML expansion and nesting, and the memory a network may plan to
use. Sizes accept a plain number of bytes or a K/M/G suffix (binary: 4M = 4 MiB).
"""

from __future__ import annotations

from . import settings
# parse_size and the units moved to settings.py with the variables; importable here as before
from .settings import GIB, KIB, MIB, Size, parse_size  # noqa: F401

# Each limit is its setting (name, default and doc in settings.py): scene and manifest files (a
# real scene is a few KB), OBJ/PLY files (trimesh holds about ten times the file while parsing),
# values after alias expansion (a YAML "billion laughs" stops here), nesting (real scenes nest
# about 5 deep).
DOCUMENT_BYTES = settings.MAX_DOCUMENT_BYTES
MESH_BYTES = settings.MAX_MESH_BYTES
DOCUMENT_VALUES = settings.MAX_DOCUMENT_VALUES
DOCUMENT_DEPTH = settings.MAX_DOCUMENT_DEPTH
# Digits of an integer literal (Python refuses above 4300 and nothing needs more than 20).
INT_DIGITS = 40


def limit(setting: Size) -> int:
    """The value of one limit now: its environment variable if set, else the default."""
    return setting.get()


def memory_limit() -> int:
    """Bytes a network may plan to use (LIGHTNET_MAX_MEMORY; default: 3/4 of RAM, at most 64 GiB)."""
    return settings.MAX_MEMORY.get()


def format_bytes(n: float) -> str:
    for unit, size in (("GiB", GIB), ("MiB", MIB), ("KiB", KIB)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} bytes"
