"""The commands the docs show are commands lightnet has, and the embedded renders run as written
(issue 24, item 9).

Every ```sh/```bash block of README.md and docs/*.md is read as shell: continuation lines joined,
comments dropped. For each `lightnet ...` call in it (also `.venv/bin/lightnet`, inside `$(...)` or
after `&&`), the subcommand must exist and every option it passes must be one that subcommand's
`--help` lists: a renamed or removed flag fails here, not in a user's shell. Each script a block
runs (`bash scripts/x.sh`, `python bench/x.py`) must exist.

Run as written, in doc order, in a fresh folder holding only `.venv` and a copy of `examples/`
(what a fresh clone has after `scripts/setup.sh`): every embedded `lightnet render` (no `--cluster`)
at most 64 spp, and `lightnet examples`; each must exit 0 and write the image it names, finite and
not black. Left out of the runs, and checked only as above: the cluster, server and container
commands (their flows have tests of their own: tests/api, tests/distribution, scripts/ci-*.sh) and
renders of more than 64 spp (the 4096-spp references of docs/photonmap.md: minutes each).
"""

from __future__ import annotations

import functools
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
LIGHTNET = REPO / ".venv" / "bin" / "lightnet"
SHELLS = {"sh", "bash", "shell", "console"}
OPERATORS = {"&&", "||", "|", ";", "&", "(", ")", ">", ">>", "<", "$", "$("}
TWO_WORD = {"job", "serve"}          # subcommands that take a subcommand of their own
MAX_RUN_SPP = 64


def shell_lines(path: Path) -> list[tuple[int, str]]:
    """(line number, logical command) of every shell block in a markdown file."""
    out, block, pending, start = [], None, "", 0
    for no, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = raw.strip()
        if s.startswith("```"):
            block = (s[3:].strip() or "-") if block is None else None
            pending = ""
            continue
        if block not in SHELLS:
            continue
        if not pending:
            start = no
        code = _strip_comment(raw)
        if code.rstrip().endswith("\\"):
            pending += code.rstrip()[:-1] + " "
            continue
        line = (pending + code).strip()
        pending = ""
        if line:
            out.append((start, line))
    return out


def _strip_comment(line: str) -> str:
    """The line without a trailing `# comment` (a # inside quotes, or inside a word, is kept)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def tokens(line: str) -> list[str]:
    lex = shlex.shlex(line, posix=True, punctuation_chars=True)
    lex.whitespace_split = True
    lex.commenters = ""
    try:
        return list(lex)
    except ValueError:
        return line.split()


def lightnet_calls(line: str) -> list[list[str]]:
    """The argument lists of each `lightnet` call on a command line."""
    toks, calls = tokens(line), []
    for i, t in enumerate(toks):
        if t == "lightnet" or t.endswith("/bin/lightnet"):   # not helm/lightnet, the chart
            args = []
            for a in toks[i + 1:]:
                if a in OPERATORS or a.startswith("$("):
                    break
                args.append(a)
            calls.append(args)
    return calls


def subcommand(args: list[str]) -> list[str]:
    words = [a for a in args if not a.startswith("-")]
    if not words:
        return []
    return words[:2] if words[0] in TWO_WORD and len(words) > 1 else words[:1]


def options(args: list[str]) -> list[str]:
    out = []
    for a in args:
        a = a.strip("[]")   # usage notation in prose blocks: [--name N]
        if a == "--" or not a.startswith("-") or re.fullmatch(r"-\d+(\.\d*)?", a):
            continue
        out.append(a.split("=", 1)[0])
    return out


@functools.lru_cache(maxsize=None)
def help_text(path: tuple[str, ...]) -> tuple[int, str]:
    p = subprocess.run([str(LIGHTNET), *path, "--help"], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "COLUMNS": "200"})
    return p.returncode, p.stdout + p.stderr


def doc_calls():
    for doc in DOCS:
        for no, line in shell_lines(doc):
            for args in lightnet_calls(line):
                yield f"{doc.relative_to(REPO)}:{no}", line, args


def test_the_docs_show_lightnet_commands():
    """The extraction finds what it must: a test reading no command would pass on anything."""
    found = list(doc_calls())
    assert len(found) >= 20
    assert any(subcommand(a) == ["render"] for _, _, a in found)
    assert any(subcommand(a) == ["job", "wait"] for _, _, a in found)
    assert lightnet_calls('ID=$(lightnet submit s.yaml --no-wait) && lightnet job wait "$ID"') == [
        ["submit", "s.yaml", "--no-wait"], ["job", "wait", "$ID"]]


def test_every_documented_lightnet_option_exists():
    problems = []
    for where, line, args in doc_calls():
        path = tuple(subcommand(args))
        rc, text = help_text(path)
        if rc != 0:
            problems.append(f"{where}: `lightnet {' '.join(path)}` is not a command: {text.strip()[-200:]}")
            continue
        for opt in options(args):
            if opt in ("-h", "--help"):
                continue
            if not re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", text):
                problems.append(f"{where}: `lightnet {' '.join(path)}` has no option {opt}")
    assert not problems, "\n".join(problems)


def test_every_documented_script_exists():
    problems = []
    for doc in DOCS:
        for no, line in shell_lines(doc):
            toks = tokens(line)
            for i, t in enumerate(toks[:-1]):
                if t in ("bash", "sh", "python", "python3") or t.endswith("/python"):
                    target = toks[i + 1]
                    if re.match(r"(scripts|bench|deploy|examples|tests)/\S+\.(sh|py)$", target) \
                            and not (REPO / target).is_file():
                        problems.append(f"{doc.relative_to(REPO)}:{no}: {target} does not exist")
    assert not problems, "\n".join(problems)


def _runnable(args: list[str]) -> bool:
    sub = subcommand(args)
    if sub == ["examples"]:
        return True
    if sub != ["render"] or "--cluster" in args:
        return False
    spp = int(args[args.index("--spp") + 1]) if "--spp" in args else 16
    return spp <= MAX_RUN_SPP


def _outputs(args: list[str]) -> list[str]:
    for flag in ("-o", "--output"):
        if flag in args:
            out = args[args.index(flag) + 1]
            extra = [str(Path(out).with_suffix(".png"))] if "--png" in args and out.endswith(".exr") else []
            return [out, *extra]
    return ["out.exr"]


def _check_image(path: Path) -> None:
    if path.suffix == ".png":
        from PIL import Image
        a = np.asarray(Image.open(path), dtype=np.float64)
    else:
        from lightnet.io.exr import read_exr
        a, _ = read_exr(path)
    assert np.all(np.isfinite(a)) and a.mean() > 0, f"{path}: not a finite, lit image"


@pytest.mark.slow
def test_embedded_renders_in_the_docs_run_as_written(tmp_path):
    runs = []
    for doc in DOCS:
        for no, line in shell_lines(doc):
            calls = lightnet_calls(line)
            if calls and all(_runnable(a) for a in calls):
                runs.append((f"{doc.relative_to(REPO)}:{no}", line, calls))
    kinds = {tuple(subcommand(a)) for _, _, calls in runs for a in calls}
    assert ("render",) in kinds and ("examples",) in kinds
    (tmp_path / ".venv").symlink_to(REPO / ".venv")
    shutil.copytree(REPO / "examples", tmp_path / "examples",
                    ignore=shutil.ignore_patterns("*.exr", "*.png", "__pycache__"))
    (tmp_path / "out").mkdir()
    env = {**os.environ, "PATH": f"{REPO / '.venv' / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"}
    failures = []
    for where, line, calls in runs:   # in doc order: a render may read what `examples` wrote
        p = subprocess.run(["bash", "-c", line], cwd=tmp_path, capture_output=True, text=True,
                           timeout=600, env=env)
        if p.returncode != 0:
            failures.append(f"{where}: `{line}` exited {p.returncode}: {p.stderr.strip()[-400:]}")
            continue
        for args in calls:
            if subcommand(args) == ["render"]:
                for out in _outputs(args):
                    if not (tmp_path / out).is_file():
                        failures.append(f"{where}: `{line}` wrote no {out}")
                    else:
                        _check_image(tmp_path / out)
            else:
                words = [a for a in args if not a.startswith("-")]
                folder = tmp_path / (words[1] if len(words) > 1 else "lightnet-examples")
                if not (folder / "cornell-box" / "scene.yaml").is_file():
                    failures.append(f"{where}: `{line}` wrote no {folder}/cornell-box/scene.yaml")
    assert not failures, "\n".join(failures)
    print(f"{len(runs)} documented command lines ran", file=sys.stderr)
