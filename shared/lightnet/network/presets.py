"""The preset manifests (``direct``, ``pathtrace``, ``gi``, ...) found by bare name.

They ship inside the package (``lightnet/network/presets/*.yaml``) so an installed lightnet, a
wheel in a container, has them; the checkout's ``networks/`` is a symlink to that folder.
``LIGHTNET_PRESETS`` (folders separated by ``os.pathsep``) is searched first: a deployment adds or
overrides presets there without rebuilding an image (the Helm chart mounts a ConfigMap).
"""

from __future__ import annotations

from pathlib import Path

from .. import settings

PRESET_DIR = Path(__file__).resolve().parent / "presets"


def preset_dirs() -> list[Path]:
    """Folders searched for presets, first match wins: ``LIGHTNET_PRESETS``, then the packaged ones."""
    return [*settings.PRESETS.get(), PRESET_DIR]


def preset_path(name: str) -> Path | None:
    """The manifest file of preset ``name``, or None when no preset has that name."""
    if not name or "/" in name or "\\" in name or name.startswith("."):
        return None
    for d in preset_dirs():
        p = d / f"{name}.yaml"
        if p.is_file():
            return p
    return None


def preset_names() -> list[str]:
    """Names of every preset found, sorted."""
    names = {p.stem for d in preset_dirs() if d.is_dir() for p in d.glob("*.yaml") if p.is_file()}
    return sorted(names)


def unknown_preset(name: str, file_too: bool = True) -> str:
    """The problem of a network name that is no preset: the closest preset name and every preset,
    so a typo (``pathtrac``) is one glance from its fix. ``file_too``: the name could have been a
    manifest file as well (the CLI), so say that none exists either."""
    import difflib  # only on this error path

    names = preset_names()
    close = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}? " if close else ""
    what = f"no manifest file and no preset named {name!r}" if file_too else f"unknown preset {name!r}"
    return f"{what} ({hint}presets: {', '.join(names)})"
