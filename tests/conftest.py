"""Shared fixtures: the example scenes, the references beside the checkout (scene builders: scene_docs.py);
and the skip policy (docs/testing.md): a test may skip only for an optional tool, with a reason
that starts with ``optional:``. Any other skip fails the run, so a missing reference, a missing
redis-server or a deleted feature of the project shows up as a failure, not as a quiet "s"."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
NETWORKS = REPO / "networks"
REFERENCE = REPO.parent / "shared" / "reference" / "cornell-box"
SCENES = REPO.parent / "shared" / "scenes"

# Mitsuba's own RMSE against the 8192-spp references (../shared/reference/README.md).
MITSUBA_RMSE = {
    "direct": {4: 0.0666, 16: 0.0430, 64: 0.0194, 256: 0.0101, 1024: 0.0059},
    "full": {4: 0.0827, 16: 0.0498, 64: 0.0229, 256: 0.0118, 1024: 0.0068},
}


def reference(name: str) -> np.ndarray:
    from lightnet.io import read_exr
    path = REFERENCE / f"{name}.exr"
    assert path.exists(), f"reference image {path} missing: the tests need ../shared beside the checkout"
    return read_exr(path)[0]


# -- skip policy -----------------------------------------------------------------------------------

ALLOWED_SKIP_PREFIX = "optional:"
_bad_skips: list[tuple[str, str]] = []


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
    return reason.removeprefix("Skipped: ").strip()


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = _skip_reason(report)
        if not reason.startswith(ALLOWED_SKIP_PREFIX):
            _bad_skips.append((report.nodeid, reason))


def pytest_collectreport(report):
    # A whole module skipped while collecting (importorskip, allow_module_level) counts too.
    pytest_runtest_logreport(report)


def pytest_terminal_summary(terminalreporter):
    if _bad_skips:
        terminalreporter.section("skips that are not allowed", red=True)
        for nodeid, reason in _bad_skips:
            terminalreporter.line(f"{nodeid}: {reason}")
        terminalreporter.line(f"only skips whose reason starts with {ALLOWED_SKIP_PREFIX!r} (an optional tool) "
                              "are allowed; these fail the run")


def pytest_sessionfinish(session, exitstatus):
    if _bad_skips and exitstatus == 0:
        session.exitstatus = 1


@pytest.fixture(scope="session")
def cornell_scene():
    from lightnet.scene import load_scene
    return load_scene(EXAMPLES / "cornell-box" / "scene.yaml")
