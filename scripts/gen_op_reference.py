"""Write the operators' parameter tables in docs/manifest-format.md from each op's ``PARAMS``.

Each table stands between ``<!-- params: OP -->`` and ``<!-- /params -->``; the prose around it
is written by hand. ``--check`` rewrites nothing and exits 1 naming every op whose table differs
from its code, or that has no table (tests/test_op_reference_doc.py runs it on the real doc).

    .venv/bin/python scripts/gen_op_reference.py            # rewrite the tables
    .venv/bin/python scripts/gen_op_reference.py --check    # exit 1 where doc and code disagree
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

from lightnet.lighting.facade import Param
from lightnet.lighting.lengths import LENGTH_TYPES
from lightnet.lighting.registry import builtin_modules, get_op, op_names

DOC = Path(__file__).resolve().parents[1] / "docs" / "manifest-format.md"
SECTION = re.compile(r"(<!-- params: (\w+) -->\n)(.*?)(<!-- /params -->)", re.S)
TYPE_NAMES = {int: "int", float: "float", bool: "bool", str: "", list: "list", LENGTH_TYPES: "length"}


def _value(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, str):
        return f"`{v}`"
    if isinstance(v, dict):
        return "`{" + ", ".join(f"{k}: {x:g}" for k, x in v.items()) + "}`"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _row(name: str, decl: Param) -> str:
    kind = " ".join(t for t in (TYPE_NAMES[decl.type], getattr(decl.check, "text", "")) if t)
    cells = [f"`{name}`", kind, _value(decl.default), decl.doc]
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def table(op: str) -> str:
    """The markdown table of op ``op``'s params, in declaration order."""
    rows = [_row(name, decl) for name, decl in get_op(op).PARAMS.items()]
    return "\n".join(["| param | type | default | meaning |", "|---|---|---|---|", *rows]) + "\n"


def builtin_ops() -> list[str]:
    """The ops lightnet ships, those of the lighting tree's modules (the registry discovers them):
    plugins a program registers (tests do) document themselves."""
    shipped = set(builtin_modules())
    return [op for op in op_names() if get_op(op).__module__ in shipped]


def regenerate(text: str) -> tuple[str, list[str]]:
    """``text`` with every table rewritten from the code, and the problems: ops whose table
    differed or is missing, tables naming no registered op."""
    problems, seen, shipped = [], [], builtin_ops()

    def fill(m: re.Match) -> str:
        op = m.group(2)
        seen.append(op)
        if op not in shipped:
            problems.append(f"{op}: a table for an op that is not registered")
            return m.group(0)
        new = table(op)
        if m.group(3) != new:
            problems.append(f"{op}: the table differs from {get_op(op).__name__}.PARAMS")
        return m.group(1) + new + m.group(4)
    out = SECTION.sub(fill, text)
    problems += [f"{op}: no table (add <!-- params: {op} --> <!-- /params -->)" for op in shipped if op not in seen]
    return out, problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 where doc and code disagree")
    ap.add_argument("--doc", type=Path, default=DOC, help="the markdown file (default: docs/manifest-format.md)")
    a = ap.parse_args(argv)
    text = a.doc.read_text()
    new, problems = regenerate(text)
    if a.check:
        for p in problems:
            print(f"{a.doc}: {p}", file=sys.stderr)
        return 1 if problems else 0
    missing = [p for p in problems if "differs" not in p]
    for p in missing:
        print(f"{a.doc}: {p}", file=sys.stderr)
    if new != text:
        a.doc.write_text(new)
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
