"""One home for errors: every exception class of the library is defined in lightnet/errors.py (a
private signal used inside one module may stay, with a comment saying why), and the old import
paths still give the same classes."""

from __future__ import annotations

import ast
import builtins
import importlib
from pathlib import Path

import pytest

import lightnet
from lightnet import errors

PKG = Path(lightnet.__file__).resolve().parent
BUILTIN_EXCEPTIONS = {n for n, v in vars(builtins).items() if isinstance(v, type) and issubclass(v, BaseException)}


def _exception_classes() -> dict[str, tuple[Path, ast.ClassDef]]:
    """Every class in the package deriving (by name, through any module) from an exception."""
    classes = []
    for f in sorted(PKG.rglob("*.py")):
        tree = ast.parse(f.read_text(encoding="utf-8"), str(f))
        classes += [(f, n) for n in ast.walk(tree) if isinstance(n, ast.ClassDef)]

    def base_names(c: ast.ClassDef) -> set[str]:
        return {b.attr if isinstance(b, ast.Attribute) else getattr(b, "id", "") for b in c.bases}

    names = set(BUILTIN_EXCEPTIONS) | {"HTTPException", "RedisError", "ConnectionError"}
    found: dict[str, tuple[Path, ast.ClassDef]] = {}
    while True:
        new = {c.name: (f, c) for f, c in classes if c.name not in found and base_names(c) & (names | set(found))}
        if not new:
            return found
        found.update(new)


def test_every_exception_class_lives_in_errors_py():
    found = _exception_classes()
    assert {"LightnetError", "LimitError", "BadTileResult", "IntegrityError", "PermanentError",
            "SessionEnded", "BlobMissing", "ApiError"} <= set(found)
    elsewhere = {n: str(f.relative_to(PKG)) for n, (f, _) in found.items()
                 if f.name != "errors.py" or f.parent != PKG}
    public = {n: where for n, where in elsewhere.items() if not n.startswith("_")}
    assert not public, f"move these exception classes to lightnet/errors.py: {public}"
    for name, where in elsewhere.items():   # private ones: a comment above says why they stay
        f, node = found[name]
        above = f.read_text(encoding="utf-8").splitlines()[node.lineno - 2]
        assert above.lstrip().startswith("#"), f"{where}: {name} needs a comment saying why it is not in errors.py"


@pytest.mark.parametrize("module, name", [
    ("lightnet.jobs.limits", "LimitError"),
    ("lightnet.cluster.tile_wire", "BadTileResult"),
    ("lightnet.distribution.integrity", "IntegrityError"),
    ("lightnet.distribution.worker", "PermanentError"),
    ("lightnet.distribution.guard", "SessionEnded"),
    ("lightnet.distribution.blobs", "BlobMissing"),
    ("lightnet.client", "ApiError"),
    ("lightnet.jobs.submit", "RequestError"),
])
def test_the_old_import_paths_give_the_same_class(module, name):
    assert getattr(importlib.import_module(module), name) is getattr(errors, name)


def test_the_classes_keep_their_bases_and_fields():
    # user errors are LightnetErrors; the cluster's internal signals deliberately are not
    for name in ("LimitError", "IntegrityError", "ApiError", "SessionEnded"):
        assert issubclass(getattr(errors, name), errors.LightnetError), name
    assert issubclass(errors.SessionEnded, errors.ClusterError)
    assert issubclass(errors.RequestError, errors.ValidationError)
    for name in ("PermanentError", "BlobMissing", "BadTileResult"):
        assert not issubclass(getattr(errors, name), errors.LightnetError), name
    e = errors.LimitError("max_spp", "spp", "spp: 9 exceeds", too_large=True)
    assert (e.limit, e.field, e.too_large, str(e)) == ("max_spp", "spp", True, "spp: 9 exceeds")
    assert errors.BadTileResult("bad", 3).index == 3
    a = errors.ApiError(422, {"message": "bad scene", "problems": [{"path": "a", "message": "x"},
                                                                   {"path": "b", "message": "y"}]}, "?")
    assert str(a) == "HTTP 422: bad scene\n  a: x\n  b: y" and a.status == 422
