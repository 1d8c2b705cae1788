"""XML read into elements that remember their line and column, for ``file:line:col`` errors.

Through the bounded reader (regular files, size-limited) and expat, with document type
declarations refused: a tree has no use for entities, and refusing them rules out entity
expansion bombs and external entities whatever the expat version.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

from screwdrive.spec.reading import UnreadableFile, read_bytes
from screwdrive.spec.schema import FileError, Mark, Problem, SpecError

#: BT.CPP's own nesting limit (kMaxNestingDepth in src/xml_parsing.cpp).
MAX_DEPTH = 256


@dataclass
class Element:
    tag: str
    attrs: dict[str, str]
    mark: Mark
    children: list[Element] = field(default_factory=list)

    def at(self, message: str) -> Problem:
        return Problem(self.mark, message)


class _Refused(Exception):
    pass


def read_xml(path: str | Path) -> Element:
    """The root element of XML file ``path``; raise SpecError located at the problem."""
    shown = str(path)
    try:
        data = read_bytes(path)
    except UnreadableFile as exc:
        raise FileError(shown, exc.reason) from None
    parser = expat.ParserCreate()
    stack: list[Element] = []
    root: list[Element] = []

    def here() -> Mark:
        return Mark(shown, parser.CurrentLineNumber, parser.CurrentColumnNumber + 1)

    def start(tag: str, attrs: dict[str, str]) -> None:
        element = Element(tag, dict(attrs), here())
        if len(stack) >= MAX_DEPTH:
            raise _Refused(f"XML nested deeper than {MAX_DEPTH} levels (BehaviorTree.CPP's limit)")
        (stack[-1].children if stack else root).append(element)
        stack.append(element)

    def end(tag: str) -> None:
        stack.pop()

    def doctype(*_args: object) -> None:
        raise _Refused("a DOCTYPE is not allowed in a tree file (no entities)")

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = doctype
    try:
        parser.Parse(data, True)
    except _Refused as exc:
        raise SpecError([Problem(here(), str(exc))]) from None
    except expat.ExpatError as exc:
        raise SpecError([Problem(Mark(shown, exc.lineno, exc.offset + 1),
                                 f"XML syntax error: {expat.ErrorString(exc.code)}")]) from None
    if not root:
        raise SpecError([Problem(Mark(shown, 1, 1), "no XML element found")])
    return root[0]
