"""Safe XML parsing and the small value readers shared by the lanelet and obstacle readers.

Every failure is a :class:`MapError` whose message names the file, the element (tag, id) and the
source line, so a user can open the file at the right place.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from lxml import etree

from geovla_core.maps import MapError

__all__ = ["child_float", "ctx", "parse", "parse_float", "points", "ref", "text_float", "value"]

_PARSER_KW = {"resolve_entities": False, "no_network": True, "huge_tree": False, "remove_comments": True}


def parse(path: Path) -> etree._Element:
    """Parse ``path`` and return the ``<commonRoad>`` root element."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MapError(f"{path}: cannot read file: {exc.strerror or exc}") from None
    try:
        root = etree.fromstring(data, etree.XMLParser(**_PARSER_KW))
    except etree.XMLSyntaxError as exc:
        raise MapError(f"{path}: malformed XML at line {exc.lineno}: {exc.msg}") from None
    if root is None or not isinstance(root.tag, str) or root.tag != "commonRoad":
        tag = getattr(root, "tag", None)
        raise MapError(f"{path}: not a CommonRoad file (root element is <{tag}>, expected <commonRoad>)")
    return root


def ctx(path: Path, elem: etree._Element, owner: str | None = None) -> str:
    """``"file.xml, lanelet 12 (line 40)"``; ``owner`` names the enclosing element when ``elem`` has no id."""
    tag = elem.tag if isinstance(elem.tag, str) else "element"
    eid = elem.get("id")
    what = f"{tag} {eid}" if eid is not None else f"<{tag}>"
    if owner:
        what = f"{owner} {what}" if eid is None else what
    return f"{path}, {what} (line {elem.sourceline})"


def text_float(elem: etree._Element | None, where: str, field: str) -> float:
    """The finite float in ``elem``'s text."""
    if elem is None:
        raise MapError(f"{where}: missing <{field}>")
    return parse_float(elem.text, where, f"<{field}>")


def parse_float(raw: str | None, where: str, field: str) -> float:
    """The finite float in the string ``raw`` (element text or attribute value)."""
    raw = (raw or "").strip()
    try:
        val = float(raw)
    except ValueError:
        raise MapError(f"{where}: {field} is not a number: {raw[:40]!r}") from None
    if not math.isfinite(val):
        raise MapError(f"{where}: {field} is not finite: {raw[:40]!r}")
    return val


def child_float(elem: etree._Element, tag: str, where: str) -> float:
    return text_float(elem.find(tag), where, tag)


def value(elem: etree._Element | None, where: str, field: str) -> tuple[float, bool] | None:
    """A CommonRoad value ``<exact>`` or ``<intervalStart>/<intervalEnd>``: ``(value, is_interval)``
    with the interval's midpoint; None if ``elem`` is None."""
    if elem is None:
        return None
    exact = elem.find("exact")
    if exact is not None:
        return text_float(exact, where, f"{field}/exact"), False
    lo, hi = elem.find("intervalStart"), elem.find("intervalEnd")
    if lo is not None and hi is not None:
        a, b = text_float(lo, where, f"{field}/intervalStart"), text_float(hi, where, f"{field}/intervalEnd")
        if b < a:
            raise MapError(f"{where}: <{field}> interval end {b} < start {a}")
        return 0.5 * (a + b), True
    if len(elem) == 0 and (elem.text or "").strip():  # plain number, seen in hand-written files
        return text_float(elem, where, field), False
    raise MapError(f"{where}: <{field}> has neither <exact> nor an interval")


def points(elem: etree._Element, where: str) -> np.ndarray:
    """The ``<point><x/><y/></point>`` children of ``elem`` as an (N, 2) array."""
    pts = elem.findall("point")
    out = np.empty((len(pts), 2), dtype=np.float64)
    for i, p in enumerate(pts):
        w = f"{where}, point {i}"
        out[i, 0] = child_float(p, "x", w)
        out[i, 1] = child_float(p, "y", w)
    return out


def ref(elem: etree._Element, where: str) -> str:
    r = elem.get("ref")
    if r is None or not r.strip():
        raise MapError(f"{where}: <{elem.tag}> without a ref attribute (line {elem.sourceline})")
    return r.strip()
