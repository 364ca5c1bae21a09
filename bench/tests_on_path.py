"""Imported for its effect: puts tests/ on sys.path, so a benchmark can use the test helpers
(``from helpers.scene_docs import scene_file``, tests/helpers/) the way pytest does
(``pythonpath = ["tests"]`` in pyproject.toml). The one place in bench/ that names that folder."""

from __future__ import annotations

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))
