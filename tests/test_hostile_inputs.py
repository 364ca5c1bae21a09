"""Hostile files, runaway parameters and impossible outputs end in `lightnet: error: ...` (exit 2)
naming the field or file, never a traceback (issue 8). Timing and memory are measured by
bench/hostile_inputs.py, not asserted here.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from helpers.hostile_cases import make_cases
from lightnet.cli import main


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return {c.name: c for c in make_cases(tmp_path_factory.mktemp("hostile"))}


def _names():
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as d:
        return [c.name for c in make_cases(Path(d))]


CASE_NAMES = _names()


@pytest.mark.parametrize("name", CASE_NAMES)
def test_each_bad_input_is_one_clear_error(name, cases, capsys, monkeypatch):
    case = cases[name]
    for k, v in case.env.items():
        monkeypatch.setenv(k, v)
    try:
        rc = main(["render", "-q", *case.args])  # any exception but SystemExit fails the test
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "lightnet: error: " in err and case.expect in err, err
    assert "Traceback" not in err
    # Values are cut in messages: nothing the user wrote is echoed at length.
    assert max(len(line) for line in err.splitlines()) < 400, err[:1000]


# The issue's own list, as real processes: exit status, stderr, no traceback, no image written.
PROCESS_CASES = ["scene: alias bomb", "scene: 5 MB of data", "scene: non-UTF-8 (latin-1)", "scene: UTF-16 with BOM",
                 "scene: deep nesting (block)", "scene: 5000-digit integer", "scene: fov_axis: [x]",
                 "manifest: output: 1", "manifest: photons: 1e12", "args: --exposure nan", "args: output is a directory"]


@pytest.mark.parametrize("name", PROCESS_CASES)
def test_issue_cases_as_processes(name, cases):
    case = cases[name]
    out_png = None
    r = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", "-q", *case.args], capture_output=True,
                       text=True, timeout=120, env={**os.environ, **case.env})
    assert r.returncode == 2, r.stderr
    assert case.expect in r.stderr and "lightnet: error:" in r.stderr
    assert "Traceback" not in r.stderr
    for a, b in zip(case.args, case.args[1:]):
        if a == "-o":
            out_png = b
    assert out_png is None or not os.path.isfile(out_png)


def test_output_checked_before_the_render(tmp_path, capsys):
    """A bad output path fails before the scene is even read (the missing scene is not what is reported)."""
    rc = main(["render", "-q", str(tmp_path / "no-such-scene.yaml"), "-o", str(tmp_path / "x.tiff")])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown image format '.tiff'" in err and "no-such-scene" not in err


def test_limits_are_configurable(tmp_path, monkeypatch, capsys):
    from helpers.scene_docs import scene_file
    scene = scene_file(tmp_path, 8)
    monkeypatch.setenv("LIGHTNET_MAX_DOCUMENT_BYTES", "1K")
    assert main(["render", "-q", str(scene), "-o", str(tmp_path / "a.exr")]) == 2
    assert "above the 1.0 KiB limit" in capsys.readouterr().err
    monkeypatch.setenv("LIGHTNET_MAX_DOCUMENT_BYTES", "4M")
    monkeypatch.setenv("LIGHTNET_MAX_MEMORY", "1K")
    assert main(["render", "-q", str(scene), "-o", str(tmp_path / "a.exr")]) == 2
    assert "LIGHTNET_MAX_MEMORY" in capsys.readouterr().err
    monkeypatch.setenv("LIGHTNET_MAX_MEMORY", "1G")
    assert main(["render", "-q", str(scene), "--spp", "1", "-o", str(tmp_path / "a.exr")]) == 0
    assert (tmp_path / "a.exr").is_file()


def test_merge_keys_and_aliases_still_work(tmp_path):
    """Legitimate YAML keeps working: anchors, aliases and << merges (overriding a merged key is
    not a duplicate key)."""
    import yaml
    from helpers.scene_docs import scene_doc
    from lightnet.scene import load_scene_file
    text = yaml.safe_dump(scene_doc()).replace(
        "materials:\n", "materials:\n  base: &base {type: diffuse, reflectance: 0.5}\n"
        "  grey: {<<: *base, reflectance: 0.25}\n  same: *base\n", 1)
    p = tmp_path / "s.yaml"
    p.write_text(text)
    desc = load_scene_file(p)
    assert desc.materials["grey"].reflectance.tolist() == [0.25] * 3
    assert desc.materials["same"].reflectance.tolist() == [0.5] * 3
