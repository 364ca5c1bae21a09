"""Issue 24, item 2: nothing waits in silence during the lighting setup (embedded).

Photon shooting, the kd-tree and the irradiance cache's pre-pass report progress through
``NodeContext.progress`` (lighting/facade.py); the CLI shows it on its one progress display
(progress.py), as plain lines when stderr is no terminal. Reporting changes no image.
"""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest

from helpers.scene_docs import scene_file
from lightnet.api import load_scene, render_result
from lightnet.network.manifest import parse_manifest
from lightnet.progress import Progress, count
from lightnet.render import RenderSettings


def _manifest(nodes: dict, output: str):
    return parse_manifest({"network": "progress24", "output": output, "nodes": nodes})


PHOTONS = {"g": {"op": "photonmap", "params": {"map": "global", "photons": 6000, "chunk_size": 1000, "k": 20,
                                                "precompute": True, "precompute_stride": 4}}}


def _render(tmp_path, manifest, calls=None):
    scene = load_scene(scene_file(tmp_path, 12))
    cb = None if calls is None else (lambda node, stage, done, total: calls.append((node, stage, done, total)))
    return render_result(scene, manifest, RenderSettings(spp=1, seed=3, threads=1), setup_progress=cb)


def _by_stage(calls):
    out: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for node, stage, done, total in calls:
        out.setdefault((node, stage), []).append((done, total))
    return out


def _monotone_to_total(seq):
    done = [d for d, _ in seq]
    totals = {t for _, t in seq}
    assert len(totals) == 1, seq                      # one total per stage
    assert done == sorted(done), seq                  # never goes back
    assert done[0] == 0 and done[-1] == totals.pop(), seq   # starts at 0, ends at the total


def test_photonmap_setup_reports_photons_tree_and_sites(tmp_path):
    calls = []
    _render(tmp_path, _manifest(PHOTONS, "g"), calls)
    stages = _by_stage(calls)
    assert set(stages) == {("g", "global photons"), ("g", "global map kd-tree"), ("g", "global map irradiance")}
    for seq in stages.values():
        _monotone_to_total(seq)
    shots = stages[("g", "global photons")]
    assert shots[-1] == (6000, 6000) and len(shots) == 1 + 6   # one report per chunk of 1000, after the 0
    # stages in the order the work is done: shooting, then the tree, then the sites' irradiance
    order = [s for _, s, _, _ in calls]
    assert order.index("global photons") < order.index("global map kd-tree") < order.index("global map irradiance")


def test_irradiance_cache_reports_prepass_and_fill(tmp_path):
    nodes = {"direct": {"op": "direct"},
             "ind": {"op": "irradiance_gradients", "inputs": ["direct"], "params": {"prepass_spp": 1, "M": 4, "N": 8}}}
    calls = []
    _render(tmp_path, _manifest(nodes, "ind"), calls)
    stages = _by_stage(calls)
    assert ("ind", "irradiance cache pre-pass") in stages and ("ind", "irradiance cache points covered") in stages
    for seq in stages.values():
        _monotone_to_total(seq)
    covered = stages[("ind", "irradiance cache points covered")]
    assert covered[-1][1] > 0 and len(covered) >= 3   # the 0, at least one round, the end


def test_progress_reports_change_no_image(tmp_path):
    calls = []
    with_cb = _render(tmp_path, _manifest(PHOTONS, "g"), calls).image
    without = _render(tmp_path, _manifest(PHOTONS, "g")).image
    assert calls and np.array_equal(with_cb, without)


def test_plain_setup_lines_per_tenth_and_no_carriage_returns():
    out = io.StringIO()
    bar = Progress(out)   # a StringIO is no terminal: plain lines
    for done in range(0, 2_000_001, 50_000):
        bar.setup("g", "global photons", done, 2_000_000)
    text = out.getvalue()
    lines = text.splitlines()
    assert "\r" not in text
    assert len(lines) == 11, lines   # 0 %, 10 %, ... 100 %
    assert lines[-1].startswith("lightnet: lighting setup: global photons 2.0M/2.0M (node g)")
    assert "1.0M/2.0M" in lines[5]


def test_terminal_setup_line_rewritten_then_tiles_on_a_new_line():
    class Tty(io.StringIO):
        def isatty(self):
            return True
    out = Tty()
    bar = Progress(out, interval=0.0)
    bar.setup("ind", "irradiance cache points covered", 0, 4000)
    bar.setup("ind", "irradiance cache points covered", 4000, 4000)
    bar.tiles(1, 1)
    text = out.getvalue()
    assert text.count("\rlighting setup: irradiance cache points covered") == 2
    assert "4,000/4,000 (node ind)" in text
    setup_part, _, bar_part = text.rpartition("\n\r[")   # the bar starts on a line of its own
    assert setup_part and bar_part.startswith("#")


def test_count_formats():
    assert [count(n) for n in (0, 1234, 12345, 1_234_567)] == ["0", "1,234", "12.3k", "1.2M"]


def test_cli_render_shows_setup_stages_as_plain_lines(tmp_path):
    net = tmp_path / "n.yaml"
    import yaml
    net.write_text(yaml.safe_dump({"network": "progress24", "output": "g", "nodes": PHOTONS}))
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene_file(tmp_path, 12)),
                        "--network", str(net), "--spp", "1", "-o", str(tmp_path / "o.exr")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "\r" not in p.stderr
    for line in ("lightnet: lighting setup: global photons 0/6,000 (node g)",
                 "lightnet: lighting setup: global photons 6,000/6,000 (node g)",
                 "lightnet: lighting setup: global map kd-tree done (node g)",
                 "lightnet: lighting setup: global map irradiance"):
        assert line in p.stderr, p.stderr
    # the setup lines come before the first tile line
    assert p.stderr.index("global photons") < p.stderr.index(" tiles ")


def test_quiet_cli_says_nothing_of_setup(tmp_path):
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "render", str(scene_file(tmp_path, 8)),
                        "--network", "photon-gi", "-D", "nodes.global.params.photons=2000",
                        "-D", "nodes.caustic.params.photons=2000", "--spp", "1", "-q", "-o", str(tmp_path / "o.exr")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "lighting setup" not in p.stderr


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
