"""A small, safe XML reader for Mitsuba scene files: elements with their line numbers.

Safe in the ways defusedxml is: a DOCTYPE (and so any entity declaration, internal or external)
is refused before anything is expanded, the text is read within the document-size limit, and
nesting and element counts are bounded. Only the five predefined entities and character
references are decoded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

from ..documents import read_text
from ..errors import ValidationError

MAX_ELEMENTS = 500_000
MAX_DEPTH = 64


@dataclass
class Element:
    tag: str
    attrs: dict[str, str]
    line: int
    file: Path
    children: list["Element"] = field(default_factory=list)

    def where(self) -> str:
        return f"line {self.line}"


# Not in errors.py: a private signal out of expat's handlers, caught in read_xml alone and turned
# into a ValidationError there; nothing outside this module ever sees it.
class _Refused(Exception):
    pass


def read_xml(path: Path) -> Element:
    """The root element of an XML file; ValidationError with line and column otherwise."""
    text = read_text(path, "scene")
    source = str(path)
    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[Element] = []
    root: list[Element] = []
    count = [0]

    def refuse(what):
        def handler(*_):
            raise _Refused(f"line {parser.CurrentLineNumber}: {what} are not accepted (entity expansion)")
        return handler

    def start(tag, attrs):
        count[0] += 1
        if count[0] > MAX_ELEMENTS:
            raise _Refused(f"more than {MAX_ELEMENTS} elements")
        if len(stack) >= MAX_DEPTH:
            raise _Refused(f"line {parser.CurrentLineNumber}: nested more than {MAX_DEPTH} levels deep")
        el = Element(tag, dict(attrs), parser.CurrentLineNumber, path)
        (stack[-1].children if stack else root).append(el)
        stack.append(el)

    def end(tag):
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = refuse("DOCTYPE declarations")
    parser.EntityDeclHandler = refuse("ENTITY declarations")
    parser.ExternalEntityRefHandler = refuse("external entities")
    try:
        parser.Parse(text, True)
    except _Refused as exc:
        raise ValidationError([str(exc)], source) from None
    except expat.ExpatError as exc:
        raise ValidationError([f"line {exc.lineno}, column {exc.offset + 1}: not well-formed XML "
                               f"({expat.ErrorString(exc.code)})"], source) from None
    if not root:
        raise ValidationError(["no XML element"], source)
    return root[0]
