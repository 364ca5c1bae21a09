"""The lower layers never know about distribution: no import of it, of redis, msgpack, fastapi or asyncio."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import lightnet

PKG = Path(lightnet.__file__).resolve().parent
LOWER = ["scene", "geometry", "sampling", "render", "lighting", "network", "io"]
FORBIDDEN = {"redis", "msgpack", "fastapi", "asyncio", "uvicorn", "httpx", "lightnet.distribution",
             "lightnet.cluster", "lightnet.jobs"}
# The layers, lowest first (docs/architecture.md): a module may import its own layer and those below.
# Top-level modules: errors, limits, documents and settings serve every layer; the command line and
# the HTTP client are the front, above everything in the library.
LAYERS = [["errors", "limits", "documents", "settings", "cpuclock", "logs"],
          ["scene", "geometry", "sampling", "io"],
          ["lighting", "render", "network"],
          ["distribution"],
          ["cluster"],
          ["jobs"],
          ["cli", "client", "client_cli", "convert", "api", "progress"]]


def _imports(path: Path) -> set[str]:
    mods = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the module's package
                pkg = path.relative_to(PKG.parent).with_suffix("").parts[:-node.level]
                base = ".".join(pkg + ((node.module,) if node.module else ()))
                mods.add(base)
                mods.update(f"{base}.{a.name}" for a in node.names)
            else:
                mods.add(node.module)
    return mods


def _bad(mod: str) -> bool:
    return any(mod == f or mod.startswith(f + ".") for f in FORBIDDEN)


def test_no_lower_module_imports_the_distribution_layer():
    files = [f for layer in LOWER for f in (PKG / layer).rglob("*.py")]
    assert len(files) > 20
    offenders = {str(f.relative_to(PKG)): sorted(m for m in _imports(f) if _bad(m)) for f in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_embedded_render_loads_none_of_them():
    code = ("import sys, lightnet.cli\n"
            "from lightnet.network import build_network, load_manifest\n"
            "from lightnet.render import Renderer\n"
            "from lightnet.lighting.registry import op_names\n"
            "op_names()\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in {'redis','msgpack','fastapi','asyncio','uvicorn','httpx'}"
            " or m.startswith(('lightnet.distribution', 'lightnet.cluster', 'lightnet.jobs'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_checker_would_notice(tmp_path):
    f = PKG / "render" / "renderer.py"
    assert not any(_bad(m) for m in _imports(f))
    bad = tmp_path / "x.py"
    bad.write_text("import redis\nfrom msgpack import packb\n")
    assert all(_bad(m) for m in _imports(bad))


def _layer(mod: str) -> int | None:
    parts = mod.split(".")
    if parts[0] != "lightnet" or len(parts) < 2:
        return None
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    return None


def test_every_module_imports_only_its_own_layer_and_lower():
    offenders = {}
    files = list(PKG.rglob("*.py"))
    for f in files:
        rel = f.relative_to(PKG.parent).with_suffix("").parts
        if len(rel) < 2 or rel[1] == "__init__":
            continue
        mine = _layer(".".join(rel))
        assert mine is not None, f"{f}: in no layer of LAYERS (add it there and in docs/architecture.md)"
        up = sorted(m for m in _imports(f) if (_layer(m) or 0) > mine)
        if up:
            offenders[str(f.relative_to(PKG))] = up
    assert offenders == {}


def test_the_library_never_imports_the_http_app():
    bad = {str(f.relative_to(PKG)) for f in PKG.rglob("*.py")
           if any(m.split(".")[0] == "lightnet_coordinator" for m in _imports(f))}
    assert bad == set()


def test_the_layer_picture_in_the_docs_names_every_layer():
    """docs/architecture.md's diagram stays true: every folder or module of LAYERS is in a box of it,
    and its boxes stand in the same order, top (front) to bottom (foundation)."""
    doc = (PKG.parents[1] / "docs" / "architecture.md").read_text()
    block = doc.split("```mermaid", 1)[1].split("```", 1)[0]
    boxes = [line.split("<b>", 1)[1].split("</b>", 1)[0] for line in block.splitlines() if "<b>" in line]
    where = {}
    for i, box in enumerate(boxes):
        for part in box.replace("·", " ").split():
            where[part.strip("/").removesuffix(".py")] = i
    for depth, names in enumerate(LAYERS):
        for n in names:
            assert n in where, f"{n}: missing from the diagram in docs/architecture.md"
    order = [max(where[n] for n in names) for names in LAYERS]
    assert order == sorted(order, reverse=True), "the diagram's boxes are not in layer order"
