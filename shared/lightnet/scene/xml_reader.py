"""A small, safe XML reader for Mitsuba scene files: elements with their line numbers.

Parsed by defusedxml's parser with ``forbid_dtd``: a DOCTYPE (and so any entity declaration,
internal or external: entity-expansion bombs, external entities) is refused before anything is
expanded, with an error naming the file. The text is read within the document-size limit, and
nesting and element counts are bounded. Only the five predefined entities and character
references are decoded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.etree.ElementTree import ParseError

import defusedxml
from defusedxml.ElementTree import DefusedXMLParser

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
    stack: list[Element] = []
    root: list[Element] = []
    count = [0]

    class Target:  # defusedxml's parser calls these; the line is expat's, read as each element opens
        def start(self, tag, attrs):
            count[0] += 1
            line = parser.parser.CurrentLineNumber
            if count[0] > MAX_ELEMENTS:
                raise _Refused(f"more than {MAX_ELEMENTS} elements")
            if len(stack) >= MAX_DEPTH:
                raise _Refused(f"line {line}: nested more than {MAX_DEPTH} levels deep")
            el = Element(tag, dict(attrs), line, path)
            (stack[-1].children if stack else root).append(el)
            stack.append(el)

        def end(self, tag):
            stack.pop()

        def data(self, text):
            pass

        def close(self):
            return None

    parser = DefusedXMLParser(target=Target(), forbid_dtd=True, forbid_entities=True, forbid_external=True)
    try:
        parser.feed(text)
        parser.close()
    except _Refused as exc:
        raise ValidationError([str(exc)], source) from None
    except defusedxml.DTDForbidden:
        raise ValidationError([f"line {parser.parser.CurrentLineNumber}: DOCTYPE declarations are not accepted "
                               "(entity expansion, external entities)"], source) from None
    except defusedxml.DefusedXmlException as exc:
        raise ValidationError([f"line {parser.parser.CurrentLineNumber}: refused: {type(exc).__name__} "
                               "(entity expansion, external entities)"], source) from None
    except ParseError as exc:
        line, col = exc.position
        msg = str(exc).split(":")[0]
        raise ValidationError([f"line {line}, column {col + 1}: not well-formed XML ({msg})"], source) from None
    if not root:
        raise ValidationError(["no XML element"], source)
    return root[0]
