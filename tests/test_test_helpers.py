"""The tests' own plumbing (tests/helpers/, docs/testing.md): nothing under tests/ edits sys.path
(pytest's ``pythonpath = ["tests"]`` is the one way in), and a worker process finds the test ops
by module name the way the cluster tests start them (``PYTHONPATH=<repo>/tests``,
``--import helpers.plugin_ops``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys

from helpers.cluster import TESTS

SYS_PATH_EDIT = re.compile(r"sys\.path\.(insert|append|extend)\(|sys\.path\s*(\+=|=[^=])")


def test_nothing_under_tests_edits_sys_path():
    offenders = [f"{p.relative_to(TESTS)}:{n}" for p in sorted(TESTS.rglob("*.py")) if p.name != "test_test_helpers.py"
                 for n, line in enumerate(p.read_text().splitlines(), 1) if SYS_PATH_EDIT.search(line)]
    assert not offenders, f"sys.path edited (use `from helpers.x import ...`, tests/helpers/): {offenders}"


def test_a_worker_imports_the_test_ops_by_module_name():
    code = ("import importlib, sys; [importlib.import_module(m) for m in sys.argv[1:]]; "
            "from lightnet.lighting.registry import op_names; print(' '.join(sorted(op_names())))")
    p = subprocess.run([sys.executable, "-c", code, "helpers.plugin_ops", "helpers.leftover_ops"],
                       capture_output=True, text=True, timeout=120, cwd="/",
                       env={**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])})
    assert p.returncode == 0, p.stderr
    names = set(p.stdout.split())
    assert {"test_chunks", "test_poisonable", "test_gated_pathtrace", "test_gated_direct",
            "test_gated_photons", "test_failing_setup"} <= names, names
