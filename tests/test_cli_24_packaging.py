"""Issue 24, item 7: the wheel stands alone: example scenes as package data (`lightnet examples`),
license metadata, and extras so that an embedded render needs neither the web stack nor Redis."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGED = REPO / "shared" / "lightnet" / "examples"


def lightnet(*args):
    return subprocess.run([sys.executable, "-m", "lightnet.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def test_packaged_examples_are_the_checkout_s():
    """The package's copies of examples/ are byte for byte the checkout's (edit both, or this fails)."""
    packaged = sorted(p.relative_to(PACKAGED) for p in PACKAGED.rglob("*.yaml"))
    assert packaged, "no packaged examples"
    assert Path("cornell-box/scene.yaml") in packaged
    for rel in packaged:
        assert (PACKAGED / rel).read_bytes() == (REPO / "examples" / rel).read_bytes(), rel
    checkout = sorted(p.relative_to(REPO / "examples") for p in (REPO / "examples").rglob("*.yaml"))
    assert checkout == packaged, "an example scene of examples/ is not packaged (copy it into shared/lightnet/examples)"


def test_examples_writes_them_out_and_they_render(tmp_path):
    dest = tmp_path / "ex"
    r = lightnet("examples", dest)
    assert r.returncode == 0, r.stderr
    scene = dest / "cornell-box" / "scene.yaml"
    assert scene.read_bytes() == (REPO / "examples" / "cornell-box" / "scene.yaml").read_bytes()
    again = lightnet("examples", dest)
    assert again.returncode == 2 and "would overwrite" in again.stderr   # never over a file silently
    assert lightnet("examples", dest, "--force").returncode == 0
    out = tmp_path / "o.exr"
    done = lightnet("render", scene, "--spp", 1, "--width", 8, "--height", 8, "-q", "-o", out)
    assert done.returncode == 0 and out.is_file(), done.stderr


def test_extras_keep_the_web_stack_and_redis_out_of_an_embedded_install():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    base = " ".join(project["dependencies"])
    for heavy in ("redis", "msgpack", "fastapi", "uvicorn", "httpx", "prometheus"):
        assert heavy not in base, heavy
    extras = project["optional-dependencies"]
    assert any(d.startswith("redis") for d in extras["cluster"])
    assert any(d.startswith("fastapi") for d in extras["api"]) and "lightnet[cluster,client]" in extras["api"]
    assert (REPO / "LICENSE").is_file() and project["license"]
    assert any(c.startswith("License :: ") for c in project["classifiers"])
    # what the images install (deploy/pyproject_deps.py) still has every role's dependencies
    deps = subprocess.run([sys.executable, str(REPO / "deploy" / "pyproject_deps.py"), str(REPO / "pyproject.toml")],
                          capture_output=True, text=True, timeout=60).stdout.split()
    assert {"redis>=5.0", "fastapi>=0.110", "httpx>=0.27"} <= set(deps) and not any("lightnet[" in d for d in deps)


def test_the_python_api_loads_no_cluster_or_web_module():
    code = ("import sys, lightnet\n"
            "lightnet.render('examples/cornell-box/scene.yaml', network='direct', spp=1, width=8, height=8)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in {'redis', 'msgpack', 'fastapi', 'uvicorn', 'httpx'}"
            " or m.startswith(('lightnet.cluster', 'lightnet.distribution', 'lightnet.jobs'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
