"""JSBSim's XML files read with an XML parser, with where each element is in the text.

An aircraft variant (:mod:`.variant`) is its base's XML with a few elements added and a few taken
out, every other byte left as the base has it (its comments, quotes and layout: the run folder
shows what JSBSim flew, and a diff against the base shows only jsbnav's change). So the elements
are found by a parser, which sees an attribute in single or double quotes and nothing inside a
comment, and the text is edited at the spans the parser gives. ElementTree builds a tree but keeps
no positions; this reads with expat, the standard library's parser under ElementTree, whose byte
index at each event gives each element's start.
"""

from __future__ import annotations

import xml.parsers.expat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ..errors import FlightError

__all__ = ["XmlElement", "XmlText", "read_xml", "defined_names"]


@dataclass(frozen=True)
class XmlElement:
    """One element of a file: its tag and attributes, where it is (UTF-8 byte offsets into
    :attr:`XmlText.data`), and its own text (its character data, not its children's, stripped)."""

    tag: str
    attributes: dict[str, str]
    start: int  # its "<"
    end: int  # just past its end tag (or past the "/>" of an empty element)
    end_tag: int | None  # its "</", None for an empty element
    text: str


@dataclass(frozen=True)
class XmlText:
    """A file's text as UTF-8 bytes and its elements in document order (the root first)."""

    data: bytes
    elements: tuple[XmlElement, ...]
    prolog_end: int  # just past the XML declaration and the white space after it; 0 without one

    @property
    def root(self) -> XmlElement:
        return self.elements[0]

    def within(self, outer: XmlElement) -> list[XmlElement]:
        """``outer`` and every element inside it."""
        return [e for e in self.elements if outer.start <= e.start and e.end <= outer.end]


def _tag_end(data: bytes, start: int) -> int:
    """Just past the ``>`` that ends the tag opening at ``start``: the first one outside a quoted
    attribute value (a value may hold a ``>``; nothing else in a tag can)."""
    quote = None
    for i in range(start + 1, len(data)):
        c = data[i]
        if quote is not None:
            if c == quote:
                quote = None
        elif c in b"\"'":
            quote = c
        elif c == 0x3E:  # ">"
            return i + 1
    raise ValueError(f"a tag at byte {start} is not closed")  # expat has refused such a file already


def read_xml(text: str, source: Path | str) -> XmlText:
    """Parse ``text`` (a file's content, as read from ``source``); a FlightError naming the file
    and the parser's reason when it is not well-formed XML."""
    data = text.encode("utf-8")
    parser = xml.parsers.expat.ParserCreate(encoding="utf-8")  # the bytes are UTF-8, whatever the declaration says
    found: list[dict] = []
    open_: list[dict] = []
    prolog = [0]

    def start(tag, attributes):
        at = parser.CurrentByteIndex
        open_.append({"tag": tag, "attributes": attributes, "start": at, "text": []})
        found.append(open_[-1])

    def end(tag):
        element = open_.pop()
        at = parser.CurrentByteIndex
        if data.startswith(b"</", at):
            element["end_tag"], element["end"] = at, data.index(b">", at) + 1
        else:  # an empty element: its start tag is all of it
            element["end_tag"], element["end"] = None, _tag_end(data, element["start"])

    def characters(chunk):
        if open_:
            open_[-1]["text"].append(chunk)

    def declaration(version, encoding, standalone):
        at = data.index(b"?>", parser.CurrentByteIndex) + 2
        while at < len(data) and data[at] in b" \t\r\n":
            at += 1
        prolog[0] = at

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = characters
    parser.XmlDeclHandler = declaration
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise FlightError(f"{source}: not well-formed XML: {exc}") from None
    elements = tuple(XmlElement(e["tag"], e["attributes"], e["start"], e["end"], e["end_tag"], "".join(e["text"]).strip())
                     for e in found)
    return XmlText(data, elements, prolog[0])


def defined_names(elements: Iterable[XmlElement]) -> set[str]:
    """The properties JSBSim system elements define: their components' names, outputs and declared
    properties (every ``name=``, ``<output>`` and ``<property>`` that is a property name, with a slash)."""
    names = set()
    for e in elements:
        if "name" in e.attributes:
            names.add(e.attributes["name"])
        if e.tag in ("output", "property"):
            names.add(e.text)
    return {n for n in names if "/" in n}
