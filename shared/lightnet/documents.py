"""Reading user documents (scene and manifest files) safely: bounded in size, expansion and depth.

Every failure is a ValidationError with one line naming the file and what is wrong, never a
traceback: a file too large, not UTF-8, a YAML alias bomb, nesting too deep, a duplicate key,
an integer with thousands of digits. Limits are in ``lightnet.limits``.
"""

from __future__ import annotations

import json
import os
import reprlib
import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer, ComposerError
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.events import AliasEvent
from yaml.nodes import MappingNode
from yaml.resolver import Resolver

from . import limits
from .errors import ValidationError

try:  # libyaml's parser when present (about 5x faster); composing stays in Python so it can count
    from yaml.cyaml import CParser as _Parser
except ImportError:  # pragma: no cover - pure-Python PyYAML
    from yaml.parser import Parser as _Parser
    from yaml.reader import Reader as _Reader
    from yaml.scanner import Scanner as _Scanner
else:
    _Reader = _Scanner = None

_BOMS = ((b"\xff\xfe\x00\x00", "UTF-32"), (b"\x00\x00\xfe\xff", "UTF-32"),
         (b"\xff\xfe", "UTF-16"), (b"\xfe\xff", "UTF-16"))


def read_document(path: str | Path, what: str = "scene") -> Any:
    """Parse a YAML (or, for ``.json``, JSON) file into plain Python values within the limits.

    ``what`` names the document in messages ("scene", "manifest"). Raises ValidationError.
    """
    path = Path(path)
    return parse_document(_read_bytes(path, what), str(path), what, is_json(path.name))


def is_json(name: str) -> bool:
    """Whether a document named ``name`` is read as JSON (a ``.json`` suffix, any case), else YAML."""
    return Path(name).suffix.lower() == ".json"


def parse_document(data: bytes, source: str, what: str = "scene", as_json: bool = False) -> Any:
    """A document's bytes (a file's, an upload's) as plain Python values: UTF-8 (``decode``), then
    JSON if ``as_json`` else YAML, within the limits. ``source`` names it in messages."""
    text = decode(data, source, what)
    return parse_json(text, source) if as_json else parse_yaml(text, source)


def read_text(path: Path, what: str = "scene") -> str:
    """The file as text: a regular file, at most LIGHTNET_MAX_DOCUMENT_BYTES, UTF-8."""
    return decode(_read_bytes(path, what), str(path), what)


def _read_bytes(path: Path, what: str) -> bytes:
    """The file's bytes: a regular file, at most LIGHTNET_MAX_DOCUMENT_BYTES."""
    source = str(path)
    cap = limits.limit(limits.DOCUMENT_BYTES)
    try:
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise ValidationError([f"cannot read {what} file: not a regular file"], source)
            data = f.read(cap + 1)  # never more than the limit, whatever the file claims
    except OSError as exc:
        raise ValidationError([f"cannot read {what} file: {exc.strerror or exc}"], source) from None
    if len(data) > cap:
        size = max(st.st_size, len(data))
        raise ValidationError([f"{what} file is {limits.format_bytes(size)}, above the "
                               f"{limits.format_bytes(cap)} limit (LIGHTNET_MAX_DOCUMENT_BYTES)"], source)
    return data


def decode(data: bytes, source: str, what: str = "scene") -> str:
    """Strict UTF-8 (a UTF-8 byte order mark is allowed); UTF-16/32 and binary named as such."""
    for bom, name in _BOMS:
        if data.startswith(bom):
            raise ValidationError([f"{what} file is {name} text (byte order mark); save it as UTF-8"], source)
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ValidationError([f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, column {col}"],
                              source) from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ValidationError([f"contains a NUL character at line {line} (UTF-16 text or a binary file?)"], source)
    return text


# --- YAML ------------------------------------------------------------------------------------


class _CountingComposer(Composer):
    """Composes nodes while counting every value the document stands for, aliases expanded.

    An alias costs the size of what it names, so ``[*a, *a, ...]`` nine levels deep (10^9 values)
    stops after a few hundred nodes instead of exhausting memory when something walks it.
    """

    def __init__(self) -> None:
        super().__init__()
        self._values = 0
        self._depth = 0
        self._sizes: dict[int, int] = {}  # id(anchored node) -> values it stands for
        self._max_values = limits.limit(limits.DOCUMENT_VALUES)
        self._max_depth = limits.limit(limits.DOCUMENT_DEPTH)

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            node = self.anchors.get(event.anchor)
            if node is not None:
                size = self._sizes.get(id(node))
                if size is None:
                    raise ComposerError(None, None, f"alias *{cut(event.anchor)} refers to a value that "
                                        "contains it (recursive)", event.start_mark)
                self._count(size, event)
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > self._max_depth:
            raise ComposerError(None, None, f"nested more than {self._max_depth} levels deep "
                                "(LIGHTNET_MAX_DOCUMENT_DEPTH)", event.start_mark)
        before = self._values
        self._count(1, event)
        node = super().compose_node(parent, index)
        self._depth -= 1
        if getattr(event, "anchor", None) is not None:
            self._sizes[id(node)] = self._values - before
        return node

    def _count(self, n: int, event) -> None:
        self._values += n
        if self._values > self._max_values:
            raise ComposerError(None, None, f"more than {self._max_values} values once aliases are expanded "
                                "(LIGHTNET_MAX_DOCUMENT_VALUES)", event.start_mark)


class _StrictConstructor(SafeConstructor):
    """SafeConstructor that rejects duplicate keys and integers too long to be meant."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # merged keys may be overridden: that is what << is for
                key = self.construct_object(key_node, deep=True)
                try:
                    duplicate = key in first_line
                except TypeError:
                    continue  # unhashable: the base class reports it
                if duplicate:
                    raise ConstructorError(None, None, f"duplicate key {shown(key)} (first at line "
                                           f"{first_line[key] + 1})", key_node.start_mark)
                first_line[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        text = str(node.value)
        digits = len(text) if len(text) <= limits.INT_DIGITS else sum(c.isdigit() for c in text)
        if digits > limits.INT_DIGITS:
            raise ConstructorError(None, None, f"integer of {digits} digits (at most {limits.INT_DIGITS})",
                                   node.start_mark)
        return super().construct_yaml_int(node)


_StrictConstructor.add_constructor("tag:yaml.org,2002:int", _StrictConstructor.construct_yaml_int)


if _Reader is None:
    class _Loader(_CountingComposer, _Parser, _StrictConstructor, Resolver):
        def __init__(self, stream):
            _Parser.__init__(self, stream)
            _StrictConstructor.__init__(self)
            Resolver.__init__(self)
            _CountingComposer.__init__(self)
else:  # pragma: no cover
    class _Loader(_Reader, _Scanner, _Parser, _CountingComposer, _StrictConstructor, Resolver):
        def __init__(self, stream):
            _Reader.__init__(self, stream)
            _Scanner.__init__(self)
            _Parser.__init__(self)
            _StrictConstructor.__init__(self)
            Resolver.__init__(self)
            _CountingComposer.__init__(self)


def parse_yaml(text: str, source: str = "<string>") -> Any:
    """One YAML document as plain values (safe tags only), within the limits."""
    loader = None
    try:
        loader = _Loader(text)
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        raise ValidationError([f"not valid YAML: {yaml_problem(exc)}"], source) from None
    except RecursionError:  # deeper than Python's stack despite the depth limit (tiny stacks)
        raise ValidationError(["not valid YAML: nested too deeply"], source) from None
    finally:
        if loader is not None:
            loader.dispose()


def yaml_problem(exc: yaml.YAMLError) -> str:
    """One line: where, then what (PyYAML's own messages span several lines with a snippet)."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        what = exc.problem or exc.context or "malformed"
        if exc.context and exc.problem:
            what = f"{exc.problem} ({exc.context})"
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        return cut(where + what, 160)
    return cut(str(exc).splitlines()[0] if str(exc) else type(exc).__name__, 160)


# --- JSON ------------------------------------------------------------------------------------


def parse_json(text: str, source: str = "<string>") -> Any:
    """A JSON document with the same limits as YAML (depth, values, integer digits, duplicate keys)."""
    def pairs(items):
        out = {}
        for k, v in items:
            if k in out:
                raise _JSONProblem(f"duplicate key {shown(k)}")
            out[k] = v
        return out

    def integer(s: str) -> int:
        if len(s.lstrip("-")) > limits.INT_DIGITS:
            raise _JSONProblem(f"integer of {len(s.lstrip('-'))} digits (at most {limits.INT_DIGITS})")
        return int(s)

    try:
        doc = json.loads(text, object_pairs_hook=pairs, parse_int=integer)
    except _JSONProblem as exc:
        raise ValidationError([f"not valid JSON: {exc}"], source) from None
    except json.JSONDecodeError as exc:
        raise ValidationError([f"not valid JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}"], source) from None
    except RecursionError:
        raise ValidationError([f"not valid JSON: nested more than {limits.limit(limits.DOCUMENT_DEPTH)} "
                               "levels deep"], source) from None
    except ValueError as exc:
        raise ValidationError([f"not valid JSON: {cut(str(exc))}"], source) from None
    _check_shape(doc, source)
    return doc


# Not in errors.py: a private signal out of json.loads' hooks, caught in parse_json alone and turned
# into a ValidationError there; nothing outside this module ever sees it.
class _JSONProblem(ValueError):
    pass


def _check_shape(doc: Any, source: str) -> None:
    """Depth and value count of an already parsed document (JSON has no aliases: no expansion)."""
    max_depth, max_values = limits.limit(limits.DOCUMENT_DEPTH), limits.limit(limits.DOCUMENT_VALUES)
    todo = [(doc, 1)]
    count = 0
    while todo:
        v, depth = todo.pop()
        count += 1
        if count > max_values:
            raise ValidationError([f"more than {max_values} values (LIGHTNET_MAX_DOCUMENT_VALUES)"], source)
        if isinstance(v, (list, dict)):
            if depth > max_depth:
                raise ValidationError([f"nested more than {max_depth} levels deep (LIGHTNET_MAX_DOCUMENT_DEPTH)"],
                                      source)
            todo.extend((x, depth + 1) for x in (v.values() if isinstance(v, dict) else v))


_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlong = 3, 60, 60, 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = _REPR.maxfrozenset = 6


def shown(value: Any, width: int = 80) -> str:
    """A user's value as error messages show it: repr, at most ``width`` characters.

    Bounded work whatever the value (a huge or self-referencing list is cut while it is printed,
    not after), so an error about a billion-element value costs nothing.
    """
    try:
        text = _REPR.repr(value)
    except Exception:  # a repr that fails must not hide the error being reported
        text = f"<{type(value).__name__}>"
    return cut(text, width)


def cut(text: str, width: int = 80) -> str:
    """``text`` on one line, at most ``width`` characters (an ellipsis marks the cut)."""
    text = " ".join(str(text).split())
    return text if len(text) <= width else text[: width - 3] + "..."
