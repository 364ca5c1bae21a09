"""Finding the preset manifests shipped in the repository's networks/ folder by bare name."""

from __future__ import annotations

from pathlib import Path

PRESET_DIR = Path(__file__).resolve().parents[3] / "networks"


def preset_path(name: str) -> Path | None:
    p = PRESET_DIR / f"{name}.yaml"
    return p if p.is_file() else None
