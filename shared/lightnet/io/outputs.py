"""Checking where images will be written before any rendering starts (a render that fails only
when it saves wastes its whole run)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import LightnetError

FORMATS = {".exr": "OpenEXR (linear float)", ".png": "PNG (sRGB, 8 bits)"}


def check_output(path: str | Path, also_png: bool = False) -> Path:
    """The output path, its folder created if missing; LightnetError naming the path if it has an
    unknown extension, is a directory, or its folder cannot be written."""
    out = Path(path)
    if out.suffix.lower() not in FORMATS:
        raise LightnetError(f"{out}: unknown image format {out.suffix or '(no extension)'!r}; "
                            f"use {' or '.join(FORMATS)}")
    targets = [out] + ([out.with_suffix(".png")] if also_png and out.suffix.lower() != ".png" else [])
    for t in targets:
        if t.is_dir():
            raise LightnetError(f"{t}: is a directory, not an image file")
        if t.exists() and not os.access(t, os.W_OK):
            raise LightnetError(f"{t}: exists and is not writable")
    folder = out.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LightnetError(f"{out}: cannot create the output folder {folder}: {exc.strerror or exc}") from None
    try:
        # Creating a file is the only test that also catches read-only mounts and ACLs.
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".lightnet-write-test-"):
            pass
    except OSError as exc:
        raise LightnetError(f"{out}: the output folder {folder} is not writable ({exc.strerror or exc})") from None
    return out
