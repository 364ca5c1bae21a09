"""lightnet as a user (or a container image) installs it: a wheel built from the checkout, installed
into a fresh venv outside the checkout, renders a preset by name. The presets must come from the
package itself (issue 10: they used to be found only in the checkout's networks/).

Needs PyPI (or pip's cache) for the dependencies; about a minute with a warm cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from helpers.scene_docs import scene_file

REPO = Path(__file__).resolve().parents[2]


def run(cmd: list, cwd: Path, timeout: float = 900, env: dict | None = None) -> subprocess.CompletedProcess:
    p = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                       env={**os.environ, **(env or {})})
    assert p.returncode == 0, f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p


def test_wheel_in_a_fresh_venv_renders_a_preset(tmp_path):
    assert not tmp_path.resolve().is_relative_to(REPO)
    # Built from a copy of what the package consists of: a build in the checkout would leave build/
    # behind, whose stale files setuptools puts into later wheels.
    src = tmp_path / "src"
    for part in ("pyproject.toml", "README.md", "shared", "services/coordinator/lightnet_coordinator"):
        source, dest = REPO / part, src / part
        dest.parent.mkdir(parents=True, exist_ok=True)
        if source.is_file():
            shutil.copy2(source, dest)
        else:
            shutil.copytree(source, dest, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    wheels = tmp_path / "wheels"
    run([sys.executable, "-m", "pip", "wheel", src, "-w", wheels, "--no-deps", "-q"], cwd=tmp_path)
    (wheel,) = wheels.glob("lightnet-*.whl")

    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", venv], cwd=tmp_path)
    py = venv / "bin" / "python"
    run([py, "-m", "pip", "install", "-q", wheel], cwd=tmp_path)

    # Where the installed package finds its presets, seen from a folder that is not the checkout.
    probe = ("import json, lightnet, lightnet_coordinator, pathlib; "
             "from lightnet.network.presets import preset_names, preset_path; "
             "from lightnet.network import load_manifest; "
             "print(json.dumps({'lightnet': lightnet.__file__, 'presets': preset_names(), "
             "'gi': str(preset_path('gi')), 'loaded': [load_manifest(n).name for n in preset_names()], "
             "'viewer': (pathlib.Path(lightnet_coordinator.__file__).parent / 'static' / 'index.html').is_file()}))")
    env = {"LIGHTNET_PRESETS": "", "PYTHONPATH": ""}
    info = json.loads(run([py, "-c", probe], cwd=tmp_path, env=env).stdout)
    site = str(venv.resolve())
    assert info["lightnet"].startswith(site), info["lightnet"]
    assert info["gi"].startswith(site) and info["gi"].endswith("lightnet/network/presets/gi.yaml")
    shipped = sorted(p.stem for p in (REPO / "shared" / "lightnet" / "network" / "presets").glob("*.yaml"))
    assert info["presets"] == shipped and info["loaded"] == shipped
    assert info["viewer"], "the coordinator's web viewer is not in the wheel"

    scene = scene_file(tmp_path, 16)
    out = tmp_path / "out.exr"
    run([venv / "bin" / "lightnet", "render", scene, "--network", "direct", "--spp", "2", "-q", "-o", out],
        cwd=tmp_path, env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "numba")})
    check = "import sys; from lightnet.io import read_exr; img = read_exr(sys.argv[1])[0]; print(img.shape, img.mean())"
    shape, mean = run([py, "-c", check, out], cwd=tmp_path, env=env).stdout.rsplit(" ", 1)
    assert shape == "(16, 16, 3)" and float(mean) > 0
