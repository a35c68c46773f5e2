"""lxml helpers that turn every malformed input into a :class:`MapError` naming the file, the element
(tag, OpenDRIVE id, source line) and the attribute."""

from __future__ import annotations

import math
from pathlib import Path

from lxml import etree

from geovla_core.errors import MapError

_PARSER_OPTIONS = dict(resolve_entities=False, no_network=True, huge_tree=False, remove_comments=True)


def parse_root(path: Path) -> etree._Element:
    """Parse ``path`` and return the ``<OpenDRIVE>`` root; malformed XML is a :class:`MapError`."""
    try:
        tree = etree.parse(str(path), etree.XMLParser(**_PARSER_OPTIONS))
    except etree.XMLSyntaxError as exc:
        raise MapError(f"{path}: malformed XML (line {exc.lineno}): {exc.msg}") from None
    except OSError as exc:
        raise MapError(f"{path}: cannot read: {exc}") from None
    root = tree.getroot()
    if not isinstance(root.tag, str) or etree.QName(root).localname != "OpenDRIVE":
        raise MapError(f"{path}: root element is <{root.tag}>, expected <OpenDRIVE>")
    return root


def describe(el: etree._Element, owner: str = "") -> str:
    """``"road 5, <width> (line 40)"`` style description of an element for messages."""
    tag = el.tag if isinstance(el.tag, str) else "?"
    own = f"{owner}, " if owner else ""
    ident = el.get("id")
    idpart = f" id={ident}" if ident is not None and not owner.endswith(f" {ident}") else ""
    return f"{own}<{tag}{idpart}> (line {el.sourceline})"


class Ctx:
    """The file being read plus the element currently read, so errors can name both."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, el: etree._Element | None, owner: str, msg: str) -> MapError:
        where = describe(el, owner) if el is not None else owner
        return MapError(f"{self.path}: {where}: {msg}")

    def num(self, el: etree._Element, name: str, owner: str, default: float | None = None) -> float:
        """A finite float attribute; missing (without default) or non-numeric is a MapError."""
        raw = el.get(name)
        if raw is None:
            if default is None:
                raise self.error(el, owner, f"missing attribute {name!r}")
            return default
        try:
            val = float(raw)
        except ValueError:
            raise self.error(el, owner, f"attribute {name}={raw!r} is not a number") from None
        if not math.isfinite(val):
            raise self.error(el, owner, f"attribute {name}={raw!r} is not finite")
        return val

    def integer(self, el: etree._Element, name: str, owner: str) -> int:
        raw = el.get(name)
        if raw is None:
            raise self.error(el, owner, f"missing attribute {name!r}")
        try:
            return int(raw.strip())
        except ValueError:
            try:
                val = float(raw)
            except ValueError:
                val = math.nan
            if math.isfinite(val) and val == int(val):
                return int(val)
            raise self.error(el, owner, f"attribute {name}={raw!r} is not an integer") from None

    def text(self, el: etree._Element, name: str, owner: str, default: str | None = None) -> str:
        raw = el.get(name)
        if raw is None:
            if default is None:
                raise self.error(el, owner, f"missing attribute {name!r}")
            return default
        return raw.strip()

    def poly(self, el: etree._Element, owner: str, keys: tuple[str, ...] = ("a", "b", "c", "d")) -> tuple[float, ...]:
        """Cubic polynomial coefficients (missing ones default to 0, as the standard allows)."""
        return tuple(self.num(el, k, owner, 0.0) for k in keys)
