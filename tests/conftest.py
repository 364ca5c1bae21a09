"""Fixtures every test folder shares: the example scene, the one redis-server fixture; and the skip
policy (docs/testing.md): a test may skip only for an optional tool, with a reason that starts
with ``optional:``. Any other skip fails the run, so a missing reference, a missing redis-server
or a deleted feature of the project shows up as a failure, not as a quiet "s". The helpers tests
import (paths, scenes, references, clusters, coordinators) are in tests/helpers/, not here."""

from __future__ import annotations

import pytest

from helpers.scene_docs import EXAMPLES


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


# -- fixtures -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def redis_server(tmp_path_factory):
    """A real redis-server (lightnet.cluster.local.RedisServer) on a free port, one per test module:
    the jobs, sessions and workers one module leaves are never in another's way. Not optional:
    scripts/test.sh installs redis-server, so its absence fails here, not a skip. Tests that need a
    server of their own (a password, TLS, a restart) start a RedisServer themselves."""
    from lightnet.cluster.local import RedisServer
    with RedisServer(tmp_path_factory.mktemp("redis")) as srv:
        yield srv


@pytest.fixture(scope="session")
def cornell_scene():
    from lightnet.scene import load_scene
    return load_scene(EXAMPLES / "cornell-box" / "scene.yaml")
