"""One home for settings: every LIGHTNET_* variable is declared in lightnet/settings.py, read only
through it (at call time), listed in docs/settings.md, and a bad value's error names the variable."""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest

from lightnet import limits, settings
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import ClusterError, LightnetError
from lightnet.jobs.limits import Limits
from lightnet.network import presets

REPO = Path(__file__).resolve().parents[1]
SETTINGS_PY = REPO / "shared" / "lightnet" / "settings.py"
# What the library, the app, the services and the deploy scripts are made of.
SOURCE_DIRS = ("shared", "services", "deploy")
NAME = re.compile(r"LIGHTNET_[A-Z0-9]+(?:_[A-Z0-9]+)*")
KNOWN = set(settings.BY_NAME) | {o.name for o in settings.OUTSIDE}


def _repo_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                         capture_output=True, text=True, check=True).stdout.split("\n")
    return [REPO / f for f in out if f and (REPO / f).is_file()]


def _source_py() -> list[Path]:
    return [f for f in _repo_files() if f.suffix == ".py" and f.relative_to(REPO).parts[0] in SOURCE_DIRS]


def _is_environ(node: ast.AST) -> bool:
    return (isinstance(node, ast.Attribute) and node.attr == "environ") or \
        (isinstance(node, ast.Name) and node.id == "environ")


def _environ_reads(path: Path) -> list[str]:
    """Reads of the environment in ``path`` whose key is a LIGHTNET_* name or not a literal at all."""
    bad = []
    where = path.relative_to(REPO) if path.is_relative_to(REPO) else path

    def check(key: ast.AST | None, node: ast.AST) -> None:
        literal = isinstance(key, ast.Constant) and isinstance(key.value, str)
        if not literal or key.value.startswith("LIGHTNET_"):
            bad.append(f"{where}:{node.lineno}: {ast.unparse(node)[:80]}")

    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Call):
            f = node.func
            env_method = isinstance(f, ast.Attribute) and f.attr in ("get", "pop", "setdefault") \
                and _is_environ(f.value)
            getenv = (isinstance(f, ast.Attribute) and f.attr == "getenv") or \
                (isinstance(f, ast.Name) and f.id == "getenv")
            if env_method or getenv:
                check(node.args[0] if node.args else None, node)
        elif isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Load) and _is_environ(node.value):
            check(node.slice, node)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and NAME.fullmatch(node.value):
            # a bare variable name as a value is a key about to be looked up somewhere
            bad.append(f"{where}:{node.lineno}: the name {node.value!r} outside settings.py")
    return bad


def test_no_module_but_settings_reads_a_lightnet_variable():
    files = [f for f in _source_py() if f != SETTINGS_PY]
    assert len(files) > 50 and any(f.name == "healthcheck.py" for f in files)
    bad = [b for f in files for b in _environ_reads(f)]
    assert not bad, "read these through lightnet/settings.py:\n" + "\n".join(bad)


def test_the_scan_finds_a_direct_read(tmp_path):
    """The scan above can fail: each way of reading a variable directly is caught."""
    f = tmp_path / "probe.py"
    for code in ('import os\nx = os.environ.get("LIGHTNET_REDIS")\n',
                 'import os\nx = os.environ["LIGHTNET_PORT"]\n',
                 'import os\nx = os.getenv("LIGHTNET_PORT", "8000")\n',
                 'import os\nk = "LIGHTNET_CACHE"\n',
                 'import os\ndef f(k):\n    return os.environ.get(k)\n'):
        f.write_text(code)
        assert _environ_reads(f), code
    f.write_text('import os\nx = os.environ.get("NUMBA_CACHE_DIR")\nenv = {**os.environ}\n')
    assert _environ_reads(f) == []


def test_every_lightnet_name_in_the_repository_is_a_setting_or_a_listed_script_variable():
    seen: dict[str, str] = {}
    for f in _repo_files():
        try:
            text = f.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        for m in NAME.finditer(text):
            seen.setdefault(m.group(0), str(f.relative_to(REPO)))
    assert "LIGHTNET_REDIS" in seen and "LIGHTNET_TAG" in seen
    unknown = {n: where for n, where in seen.items() if n not in KNOWN}
    assert not unknown, f"declare these in lightnet/settings.py (SETTINGS or OUTSIDE): {unknown}"


def test_docs_table_is_generated_and_current():
    doc = (REPO / "docs" / "settings.md").read_text(encoding="utf-8")
    block = doc.split(settings.BEGIN + "\n", 1)[1].split(settings.END, 1)[0]
    assert block == settings.table(), "stale: run python -m lightnet.settings --write docs/settings.md"
    for name in KNOWN:
        assert f"`{name}`" in block, name


def test_each_setting_once_with_a_doc_and_a_reader():
    names = [s.name for s in settings.SETTINGS]
    assert len(names) == len(set(names)) and len(names) >= 20
    assert not set(names) & {o.name for o in settings.OUTSIDE}
    for s in settings.SETTINGS:
        assert NAME.fullmatch(s.name) and s.doc and s.used_by, s


def test_settings_imports_only_the_standard_library():
    tree = ast.parse(SETTINGS_PY.read_text())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
             and not n.level}
    relative = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level}
    assert mods <= {"__future__", "json", "os", "re", "sys", "tempfile", "dataclasses", "pathlib", "typing"}
    assert relative == {"errors"}


def test_read_when_asked_not_at_import(monkeypatch):
    monkeypatch.setenv("LIGHTNET_MAX_RUNNING", "7")
    assert settings.MAX_RUNNING.get() == 7 and settings.get("LIGHTNET_MAX_RUNNING") == 7
    monkeypatch.setenv("LIGHTNET_MAX_RUNNING", "")
    assert settings.MAX_RUNNING.get() == 2                      # empty: the default
    monkeypatch.setenv("LIGHTNET_MAX_DOCUMENT_BYTES", "8M")
    assert limits.limit(limits.DOCUMENT_BYTES) == 8 << 20
    monkeypatch.setenv("LIGHTNET_PRESETS", "/a:/b")
    assert presets.preset_dirs()[:2] == [Path("/a"), Path("/b")]
    assert settings.MAX_RUNNING.get({"LIGHTNET_MAX_RUNNING": "3"}) == 3   # an explicit environment
    with pytest.raises(KeyError):
        settings.get("LIGHTNET_" + "NO_SUCH_THING")   # split: the repository scan would find the name


@pytest.mark.parametrize("name, value, expected", [
    ("LIGHTNET_MAX_RUNNING", "two", "expected an integer, got 'two'"),
    ("LIGHTNET_PORT", "80a", "expected an integer"),
    ("LIGHTNET_MAX_DOCUMENT_BYTES", "lots", "expected a size such as 4000000 or 4M"),
    ("LIGHTNET_MAX_MEMORY", "0", "must be at least 1"),
    ("LIGHTNET_NUMBA_FULL_REFRESH", "maybe", "expected 1 or 0"),
    ("LIGHTNET_LIMITS", "{max_spp: 1}", "not valid JSON"),
    ("LIGHTNET_CLUSTER_OPTIONS", "[", "not valid JSON"),
])
def test_a_bad_value_names_the_variable(monkeypatch, name, value, expected):
    monkeypatch.setenv(name, value)
    with pytest.raises(LightnetError) as err:
        settings.get(name)
    assert str(err.value).startswith(f"{name}: ") and expected in str(err.value)


def test_the_readers_report_the_variable(monkeypatch):
    """Through the modules that use them: the same errors, of the classes they raised before."""
    monkeypatch.setenv("LIGHTNET_CLUSTER_OPTIONS", "{")
    with pytest.raises(ClusterError, match="^LIGHTNET_CLUSTER_OPTIONS: not valid JSON"):
        ClusterOptions.from_env()
    monkeypatch.setenv("LIGHTNET_CLUSTER_OPTIONS", "null")
    with pytest.raises(ClusterError, match="expected a mapping"):
        ClusterOptions.from_env()
    monkeypatch.setenv("LIGHTNET_CLUSTER_OPTIONS", '{"window": 5}')
    assert ClusterOptions.from_env().window == 5
    with pytest.raises(LightnetError, match="^LIGHTNET_LIMITS: not valid JSON"):
        Limits.from_env({"LIGHTNET_LIMITS": "{"})
    assert Limits.from_env({"LIGHTNET_LIMITS": '{"max_spp": 9}'}).max_spp == 9
    monkeypatch.setenv("LIGHTNET_MAX_DOCUMENT_DEPTH", "deep")
    with pytest.raises(LightnetError, match="^LIGHTNET_MAX_DOCUMENT_DEPTH: expected a size"):
        limits.limit(limits.DOCUMENT_DEPTH)


def test_the_coordinator_settings_come_from_the_variables(monkeypatch):
    from lightnet_coordinator.settings import AppSettings
    for k in ("LIGHTNET_REDIS", "LIGHTNET_DATA_DIR", "LIGHTNET_API_TOKEN", "LIGHTNET_JOB_LEASE_MS",
              "LIGHTNET_RENDER_THREADS", "LIGHTNET_LIMITS", "LIGHTNET_CLUSTER_OPTIONS"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("LIGHTNET_MAX_RUNNING", "3")
    s = AppSettings.from_env()
    assert (s.concurrency, s.lease_ms, s.redis_url, s.token, s.data_dir) == \
        (3, 5000, "redis://localhost:6379/0", None, Path("lightnet-data"))
    assert AppSettings.from_env(concurrency=1).concurrency == 1        # a flag wins
    monkeypatch.setenv("LIGHTNET_RENDER_THREADS", "many")
    with pytest.raises(LightnetError, match="^LIGHTNET_RENDER_THREADS: expected an integer"):
        AppSettings.from_env()


def test_limits_keeps_its_old_names():
    assert limits.parse_size("4M") == 4 << 20 and limits.MIB == 1 << 20
    assert limits.DOCUMENT_BYTES is settings.MAX_DOCUMENT_BYTES and limits.MESH_BYTES.name == "LIGHTNET_MAX_MESH_BYTES"
