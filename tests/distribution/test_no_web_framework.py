"""FastAPI stays in the HTTP app (services/coordinator): nothing under shared/lightnet imports fastapi,
starlette or uvicorn, not even the job library the app is built on (``lightnet.jobs.store``).
The one exception is a lazy import inside the ``serve coordinator`` command function."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import lightnet

PKG = Path(lightnet.__file__).resolve().parent
WEB = ("fastapi", "starlette", "uvicorn", "lightnet_coordinator")
# (file, function) pairs allowed to import the app lazily: the CLI command that starts it
ALLOWED = {("cluster/serve.py", "_coordinator")}


def _web_imports(path: Path) -> list[tuple[str, str | None]]:
    """(module, enclosing function or None) of every import of a web framework in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    out = []

    def visit(node, func):
        for child in ast.iter_child_nodes(node):
            f = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            mods = []
            if isinstance(child, ast.Import):
                mods = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom) and not child.level and child.module:
                mods = [child.module]
            out.extend((m, func) for m in mods if m.split(".")[0] in WEB)
            visit(child, f)
    visit(tree, None)
    return out


def test_no_module_under_shared_lightnet_imports_a_web_framework():
    files = sorted(PKG.rglob("*.py"))
    assert len(files) > 40
    found = {}
    for f in files:
        rel = f.relative_to(PKG).as_posix()
        bad = [m for m, func in _web_imports(f) if (rel, func) not in ALLOWED]
        if bad:
            found[rel] = bad
    assert found == {}


def test_the_job_library_and_the_client_load_none_of_them():
    code = ("import sys\n"
            "import lightnet.cli, lightnet.client, lightnet.client_cli\n"
            "import lightnet.jobs.store, lightnet.jobs.runner, lightnet.jobs.intake\n"
            "import lightnet.cluster.stats, lightnet.jobs.images, lightnet.cluster.serve\n"
            "lightnet.cli.main.__doc__\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in %r))" % (WEB,))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_the_checker_would_notice(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("import fastapi\nfrom starlette.requests import Request\n\ndef f():\n    import uvicorn\n")
    assert _web_imports(bad) == [("fastapi", None), ("starlette.requests", None), ("uvicorn", "f")]
