"""Rendering the Helm chart (helm template) and reading docker-compose.yml, for the deploy tests."""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
CHART = REPO / "helm" / "lightnet"
COMPOSE = REPO / "docker-compose.yml"
DATA = Path(__file__).resolve().parent / "data"
RELEASE = "t"
ROLES = ("coordinator", "renderer", "lightop", "mux")


def helm_binary() -> str | None:
    """helm from $LIGHTNET_HELM, PATH, or the cache scripts/ci-helm.sh builds it into."""
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "lightnet-tools" / "bin" / "helm"
    for cand in (os.environ.get("LIGHTNET_HELM"), shutil.which("helm"), str(cache)):
        if cand and Path(cand).is_file() and os.access(cand, os.X_OK):
            return cand
    return None


def need_helm() -> str:
    h = helm_binary()
    if h is None:
        pytest.fail("helm not installed (scripts/test.sh builds it with scripts/ci-helm.sh)")
    return h


def helm(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([need_helm(), *args], capture_output=True, text=True, timeout=120)


def render(*sets: str, values: dict | None = None, tmp_path: Path | None = None) -> list[dict]:
    """The chart's manifests (`helm template`), one dict per document, empty documents dropped."""
    args = ["template", RELEASE, str(CHART)]
    for s in sets:
        args += ["--set", s]
    if values is not None:
        assert tmp_path is not None
        f = tmp_path / "values.yaml"
        f.write_text(yaml.safe_dump(values))
        args += ["-f", str(f)]
    p = helm(*args)
    if p.returncode != 0:
        raise AssertionError(f"helm template failed: {p.stderr}")
    return [d for d in yaml.safe_load_all(p.stdout) if d]


def by_kind(docs: list[dict], kind: str) -> dict[str, dict]:
    return {d["metadata"]["name"]: d for d in docs if d["kind"] == kind}


def secret_value(docs: list[dict], name: str, key: str) -> str:
    return base64.b64decode(by_kind(docs, "Secret")[name]["data"][key]).decode()


def container(docs: list[dict], role: str) -> dict:
    d = by_kind(docs, "Deployment")[f"{RELEASE}-lightnet-{role}"]
    (c,) = d["spec"]["template"]["spec"]["containers"]
    return c


_VAR = re.compile(r"\$\$|\$\{([A-Z0-9_]+)(?::?([-?])([^}]*))?\}")


def interpolate(value, env: dict[str, str]):
    """Compose's ${NAME}, ${NAME:-default}, ${NAME:?error} against ``env``, recursively; $$ is a $."""
    if isinstance(value, str):
        def sub(m):
            if m.group(0) == "$$":
                return "$"
            name, op, arg = m.group(1), m.group(2), m.group(3)
            if env.get(name):
                return env[name]
            if op == "-":
                return arg
            if op == "?":
                raise KeyError(f"{name}: {arg}")
            return ""
        return _VAR.sub(sub, value)
    if isinstance(value, list):
        return [interpolate(v, env) for v in value]
    if isinstance(value, dict):
        return {k: interpolate(v, env) for k, v in value.items()}
    return value


def compose(env: dict[str, str]) -> dict:
    """docker-compose.yml with its variables substituted (merge keys resolved by the YAML loader)."""
    return interpolate(yaml.safe_load(COMPOSE.read_text()), env)
