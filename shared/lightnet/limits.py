"""The limits on what lightnet accepts from users, each overridable from the environment.

They exist so that a hostile or mistaken input ends in a clear error within seconds instead of
exhausting memory: file sizes, YAML expansion and nesting, and the memory a network may plan to
use. Sizes accept a plain number of bytes or a K/M/G suffix (binary: 4M = 4 MiB).
"""

from __future__ import annotations

import os
import re

from .errors import LightnetError

KIB, MIB, GIB = 1 << 10, 1 << 20, 1 << 30

# Scene and manifest files: a real scene is a few KB (geometry lives in mesh files).
DOCUMENT_BYTES = ("LIGHTNET_MAX_DOCUMENT_BYTES", 4 * MIB)
# OBJ/PLY files: trimesh holds roughly ten times the file in memory while parsing.
MESH_BYTES = ("LIGHTNET_MAX_MESH_BYTES", 512 * MIB)
# Values in one document after alias expansion (a YAML "billion laughs" stops here).
DOCUMENT_VALUES = ("LIGHTNET_MAX_DOCUMENT_VALUES", 100_000)
# Nesting of lists and mappings (real scenes nest about 5 deep).
DOCUMENT_DEPTH = ("LIGHTNET_MAX_DOCUMENT_DEPTH", 64)
# Digits of an integer literal (Python refuses above 4300 and nothing needs more than 20).
INT_DIGITS = 40

_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kmgt]?)i?b?\s*$", re.IGNORECASE)
_UNITS = {"": 1, "k": KIB, "m": MIB, "g": GIB, "t": 1 << 40}


def parse_size(text: str) -> int:
    """``4000000``, ``4M``, ``8GiB`` -> bytes; ValueError otherwise."""
    m = _SIZE.match(text)
    if not m:
        raise ValueError(text)
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


def limit(setting: tuple[str, int]) -> int:
    """The value of one limit: its environment variable if set, else the default."""
    name, default = setting
    raw = os.environ.get(name)
    if raw is None or not raw.strip():
        return default
    try:
        value = parse_size(raw)
    except ValueError:
        raise LightnetError(f"{name}: expected a size such as 4000000 or 4M, got {raw[:40]!r}") from None
    if value < 1:
        raise LightnetError(f"{name}: must be at least 1, got {raw[:40]!r}")
    return value


def memory_limit() -> int:
    """Bytes a network may plan to use (LIGHTNET_MAX_MEMORY; default: 3/4 of RAM, at most 64 GiB)."""
    return limit(("LIGHTNET_MAX_MEMORY", _default_memory()))


def _default_memory() -> int:
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        ram = 8 * GIB
    return int(min(0.75 * ram, 64 * GIB))


def format_bytes(n: float) -> str:
    for unit, size in (("GiB", GIB), ("MiB", MIB), ("KiB", KIB)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} bytes"
