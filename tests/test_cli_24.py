"""Issue 24, items 1 and 4: errors that guide, and a scriptable `lightnet` (exit codes, --version,
--width/--height and -D overrides, defaults in --help, a closed pipe, plain progress lines)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from helpers.scene_docs import scene_file
from lightnet import __version__
from lightnet.io import read_exr


def lightnet(*args, **kw):
    return subprocess.run([sys.executable, "-m", "lightnet.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=120, **kw)


def test_a_misspelt_preset_names_the_closest_and_every_preset(tmp_path):
    r = lightnet("render", scene_file(tmp_path, 8), "--network", "pathtrac", "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "did you mean 'pathtrace'?" in r.stderr
    for name in ("direct", "pathtrace", "gi", "photon-gi", "caustics"):
        assert name in r.stderr


def test_a_mesh_given_as_the_scene_shows_the_lines_that_wrap_it(tmp_path):
    mesh = tmp_path / "bunny.ply"
    mesh.write_text("ply\n")
    r = lightnet("render", mesh, "-o", tmp_path / "x.exr")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "is not a scene" in r.stderr
    assert "shapes:\n      - type: mesh\n        file: bunny.ply" in r.stderr


def test_exit_codes_tell_usage_from_bad_input_from_an_unreachable_server(tmp_path):
    scene = scene_file(tmp_path, 8)
    assert lightnet("render", scene, "--no-such-option").returncode == 64       # usage
    assert lightnet("render").returncode == 64                                   # a missing argument
    assert lightnet("render", scene, "--spp", 0).returncode == 2                 # bad input
    down = lightnet("jobs", "--server", "http://127.0.0.1:9")                    # nothing listens on 9
    assert down.returncode == 4 and "cannot reach" in down.stderr, down.stderr
    assert lightnet("job", "status", "j-x", "--server", "http://127.0.0.1:9").returncode == 4


def test_version_and_defaults_in_help():
    v = lightnet("--version")
    assert v.returncode == 0 and v.stdout.strip() == f"lightnet {__version__}"
    h = lightnet("render", "--help")
    flat = " ".join(h.stdout.split())   # argparse wraps the help text
    assert "(default: the scene's camera.spp, a Mitsuba sampler's sample_count, else 16)" in flat
    assert "(default: direct)" in flat and "-D KEY=VALUE" in flat
    s = lightnet("submit", "--help", env={**__import__("os").environ, "LIGHTNET_API_TOKEN": "s3cret-token"})
    assert "(default: 16)" in s.stdout and "s3cret-token" not in s.stdout  # a secret is never shown


def test_width_height_and_defines_override_scene_and_manifest(tmp_path):
    scene = scene_file(tmp_path, 16)
    out = tmp_path / "o.exr"
    r = lightnet("render", scene, "--network", "direct", "--spp", 1, "--width", 12, "--height", 8,
                 "-D", "nodes.direct.params.samples=1", "-o", out, "--threads", 2)
    assert r.returncode == 0, r.stderr
    rgb, _ = read_exr(out)
    assert rgb.shape == (8, 12, 3)
    out2 = tmp_path / "o2.exr"
    r = lightnet("render", scene, "--network", "direct", "--spp", 1, "--width", 12, "--height", 8,
                 "-D", "nodes.direct.params.samples=4", "-o", out2, "--threads", 2)
    assert r.returncode == 0, r.stderr
    assert not np.array_equal(read_exr(out2)[0], rgb)   # the define reached the op
    bad = lightnet("render", scene, "-D", "camera.fov=-1", "-o", out)
    assert bad.returncode == 2 and "camera.fov: must be > 0" in bad.stderr
    bad = lightnet("render", scene, "-D", "nodes.nope.params.x=1", "-o", out)
    assert bad.returncode == 2 and "nodes.nope: not in the manifest" in bad.stderr
    bad = lightnet("render", scene, "-D", "novalue", "-o", out)
    assert bad.returncode == 2 and "expected key=value" in bad.stderr


def test_progress_is_plain_lines_when_stderr_is_not_a_terminal(tmp_path):
    r = lightnet("render", scene_file(tmp_path, 64), "--spp", 1, "--tile-size", 8, "-o", tmp_path / "o.exr",
                 "--threads", 2)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "tiles" in ln]
    assert lines and lines[-1].startswith("100% 64/64 tiles"), r.stderr
    assert len(lines) <= 11   # a line per tenth, not one per tile


def test_a_closed_pipe_ends_quietly(tmp_path):
    # `lightnet render ... | head -0`: the reader is gone before the summary line is written
    p = subprocess.Popen([sys.executable, "-m", "lightnet.cli", "render", str(scene_file(tmp_path, 8)), "--spp", "1",
                          "-q", "-o", str(tmp_path / "o.exr")], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 0 and "Traceback" not in err and "BrokenPipe" not in err, err


def test_a_cold_kernel_cache_is_said_once_and_a_warm_one_not(tmp_path):
    """Item 2: compiling kernels (seconds, first run only) is said, not waited through in silence."""
    import os
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}   # an empty cache: a cold start
    scene = scene_file(tmp_path, 8)
    args = ("render", scene, "--network", "direct", "--spp", 1, "--threads", 1, "-o", tmp_path / "o.exr")
    cold = lightnet(*args, env=env)
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count("compiling kernels, first run only") == 1, cold.stderr
    warm = lightnet(*args, env=env)
    assert warm.returncode == 0 and "compiling kernels" not in warm.stderr, warm.stderr


def test_a_closed_pipe_ends_quietly_for_buffered_output_too(tmp_path):
    # `lightnet examples DIR | head -0`: lines still in stdout's buffer when the command returns
    p = subprocess.Popen([sys.executable, "-m", "lightnet.cli", "examples", str(tmp_path / "ex")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 0 and "BrokenPipe" not in err and "Exception ignored" not in err, err


def test_the_exr_header_says_what_made_the_image(tmp_path):
    """Item 5 (the CLI's part): spp, network, seed, version and times in the EXR header."""
    from lightnet.io.exr import read_exr_metadata
    out = tmp_path / "o.exr"
    r = lightnet("render", scene_file(tmp_path, 8), "--network", "direct", "--spp", 3, "-q", "-o", out,
                 "-D", "seed=12345678901234")
    assert r.returncode == 0, r.stderr
    meta = read_exr_metadata(out)
    assert meta["spp"] == 3 and meta["network"] == "direct" and meta["version"] == __version__
    assert meta["seed"] == "12345678901234"            # past 32 bits: kept exactly, as a string
    assert meta["render_seconds"] > 0 and "lighting_setup_seconds" in meta


def test_the_rendering_commands_of_docs_cli_md_run_as_written(tmp_path):
    """Item 9 for docs/cli.md: its "Rendering" block, run as written in a checkout-like folder."""
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    text = (repo / "docs" / "cli.md").read_text()
    block = text.split("## Rendering", 1)[1].split("```sh\n", 1)[1].split("```", 1)[0]
    for name in (".venv", "examples"):   # what the commands name, as in a fresh clone after setup.sh
        (tmp_path / name).symlink_to(repo / name)
    p = subprocess.run(["bash", "-euo", "pipefail", "-c", block], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "out" / "cli-cb.png").is_file()
    assert read_exr(tmp_path / "out" / "cli-d.exr")[0].shape == (32, 48, 3)
