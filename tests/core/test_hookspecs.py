"""Meta-tests in the style of datasette: every hook is documented with its exact signature and tested."""

from __future__ import annotations

import inspect
import re
import types
from pathlib import Path

import pytest

from geovla_core import hookimpl, hookspecs
from geovla_core.plugins import KINDS

ROOT = Path(__file__).resolve().parents[2]
SPECS = {name: fn for name, fn in vars(hookspecs).items() if name.startswith("geovla_") and callable(fn)}


def test_every_hook_is_prefixed_and_covered_by_a_registry_kind():
    assert SPECS, "no hook specs found"
    assert set(SPECS) == {hook for hook, _ in KINDS.values()}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_hook_docstring_has_arguments_returns_example(name):
    doc = inspect.getdoc(SPECS[name]) or ""
    for section in ("Arguments:", "Returns:", "Example::"):
        assert section in doc, f"{name}'s docstring lacks '{section}'"
    for param in inspect.signature(SPECS[name]).parameters:
        assert param in doc, f"{name}'s docstring does not describe its argument '{param}'"


@pytest.mark.parametrize("name", sorted(SPECS))
def test_hook_documented_in_docs_with_exact_signature(name):
    text = (ROOT / "docs" / "plugin-hooks.md").read_text()
    params = ", ".join(inspect.signature(SPECS[name]).parameters)
    assert re.search(rf"^### `{name}\({re.escape(params)}\)`$", text, re.M), (
        f"docs/plugin-hooks.md needs a heading '### `{name}({params})`'"
    )


VALID = {
    "backbone": lambda config=None: None,
    "planner": lambda config=None: None,
    "scorer": lambda **options: None,
    "map_source": types.SimpleNamespace(suffixes=(".x",), can_load=lambda p: True, load=lambda p: None),
    "qa_generator": types.SimpleNamespace(category="lane", kind="static", generate=lambda scene, rng: None),
    "scoring_format": types.SimpleNamespace(kind="scenes", can_read=lambda p: True, load=lambda p: []),
    "scene_source": types.SimpleNamespace(scenes=lambda data, split, maps=None, **options: iter(())),
}


def test_every_hook_has_a_round_trip_case():
    assert set(VALID) == set(KINDS), "add a valid registration for the new hook to VALID"


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_each_hook_round_trips_through_its_registry(manager, kind):
    hook_name = KINDS[kind][0]
    module = types.ModuleType(f"plugin_{kind}")
    setattr(module, hook_name, hookimpl(lambda register: register(f"my-{kind}", VALID[kind], description="d")))
    manager.register(module, module.__name__)
    entry = manager.registry(kind).entry(f"my-{kind}")
    assert entry.obj is VALID[kind] and entry.plugin == module.__name__ and entry.description == "d"
