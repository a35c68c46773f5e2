"""Geo-QA category names.

The paper's five static categories are serialised exactly as ``lane``, ``geometry``, ``intersection``,
``boundary`` and ``topology``. The dynamic-object QA of the static-versus-dynamic ablation uses its own
names, all prefixed ``dyn_`` so a file can never mix the two up silently.
"""

from __future__ import annotations

STATIC_CATEGORIES: tuple[str, ...] = ("lane", "geometry", "intersection", "boundary", "topology")
DYNAMIC_CATEGORIES: tuple[str, ...] = ("dyn_count", "dyn_lead", "dyn_closing", "dyn_nearest", "dyn_motion")
KINDS: tuple[str, ...] = ("static", "dynamic")

#: id prefix of the records of each kind (``mapqa_001910`` as in the paper)
ID_PREFIX: dict[str, str] = {"static": "mapqa", "dynamic": "dynqa"}


def kind_of(category: str) -> str:
    """``"static"`` or ``"dynamic"`` for a category name (a ``dyn_`` prefix marks dynamic ones)."""
    return "dynamic" if category.startswith("dyn_") else "static"


def builtin_categories(kind: str) -> tuple[str, ...]:
    if kind == "static":
        return STATIC_CATEGORIES
    if kind == "dynamic":
        return DYNAMIC_CATEGORIES
    raise ValueError(f"unknown Geo-QA kind {kind!r}; known: static, dynamic")
