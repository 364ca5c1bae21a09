"""The operator reference in docs/manifest-format.md is generated from each op's PARAMS and agrees with it."""

from __future__ import annotations

import importlib.util

from helpers.scene_docs import REPO

_spec = importlib.util.spec_from_file_location("gen_op_reference", REPO / "scripts" / "gen_op_reference.py")
gen = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen)


def test_the_doc_agrees_with_the_code():
    text = gen.DOC.read_text()
    new, problems = gen.regenerate(text)
    assert problems == [], "run scripts/gen_op_reference.py"
    assert new == text


def test_a_drifted_table_is_named(tmp_path):
    text = gen.DOC.read_text()
    row = "| `k` | int 1..10000 | 100 |"
    assert row in text  # the generated row for photonmap's k, from its Param(int, 100, ..., in_range(1, 10_000))
    doc = tmp_path / "doc.md"
    doc.write_text(text.replace(row, "| `k` | int 1..10000 | 50 |"))
    assert gen.main(["--check", "--doc", str(doc)]) == 1
    assert gen.regenerate(doc.read_text())[1] == ["photonmap: the table differs from PhotonMapOp.PARAMS"]
    # Rewriting puts the code's default back and changes nothing else.
    assert gen.main(["--doc", str(doc)]) == 0
    assert doc.read_text() == text


def test_an_op_without_a_table_is_named():
    start, end = "<!-- params: direct -->\n", "<!-- /params -->"
    text = gen.DOC.read_text()
    i = text.index(start)
    cut = text[:i] + text[text.index(end, i) + len(end):]
    assert gen.regenerate(cut)[1] == ["direct: no table (add <!-- params: direct --> <!-- /params -->)"]
