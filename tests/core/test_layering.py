"""Imports run one way: maps -> scenes -> qa -> recipe -> planner -> scorer; the core imports no plugin or
adapter; a plugin or adapter imports only the core's public API (no ``_private`` module) and itself.

Read from the source with ``ast`` (nothing is imported), so a lazy import inside a function counts too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "geovla_core"

#: imported by every layer; import only each other
FOUNDATION = {"errors", "types", "version", "hookspecs", "plugins", "_builtin_plugins", "atomic", "io", "jsonout", "executors",
              "seeding", "yamlload", "config", "planner"}
#: the data flow, lowest first: a module imports the foundation and its own or lower layers only
LAYERS = [{"maps"}, {"scenes"}, {"qa"}, {"recipe"}, {"pretrained", "saving", "backbones", "variants"}, {"scoring"}]
#: where the layers meet (each step through its public function and the registries), and the API facade
TOP = {"cli", "quickstart", "reproduce", "__init__", "__main__", "testing", "testing_fixtures"}


def _imports(path: Path, package: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in ``path``; ``package`` is the file's package."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((node.lineno, module))
            if not node.module:  # ``from . import x``: x is a module of that package
                out += [(node.lineno, f"{module}.{a.name}") for a in node.names]
    return out


def _package_of(path: Path, root: Path, name: str) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join((name, *parts[:-1])) if path.name != "__init__.py" else ".".join((name, *parts[:-1]))


def _layer_of(top: str) -> int | None:
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return i
    return None


def core_violations() -> list[str]:
    problems = []
    for path in sorted(CORE.rglob("*.py")):
        rel = path.relative_to(CORE)
        src = rel.parts[0].removesuffix(".py")
        if src not in FOUNDATION | TOP and _layer_of(src) is None:
            problems.append(f"geovla_core/{rel}: module '{src}' is in no layer of tests/core/test_layering.py")
            continue
        for line, module in _imports(path, _package_of(path, CORE, "geovla_core")):
            where = f"geovla_core/{rel}:{line}"
            if module.startswith(("geovla_plugin", "geovla_adapter")):
                problems.append(f"{where}: the core imports the plugin/adapter {module}")
                continue
            if not module.startswith("geovla_core."):
                continue
            dst = module.split(".")[1]
            if dst == src or src in TOP:
                continue
            if src in FOUNDATION:
                if dst not in FOUNDATION:
                    problems.append(f"{where}: foundation module '{src}' imports '{dst}'")
            elif dst not in FOUNDATION:
                lo, hi = _layer_of(dst), _layer_of(src)
                if lo is None or lo > hi:
                    problems.append(f"{where}: layer '{src}' imports the higher (or top) '{dst}' ({module})")
    return problems


def _packages() -> list[tuple[Path, str]]:
    """(package dir, import name) of every plugin and adapter distribution in the repository."""
    out = []
    for dist in sorted([*ROOT.glob("plugins/*/"), *ROOT.glob("adapters/*/")]):
        for pkg in sorted(dist.glob("geovla_*/__init__.py")):
            out.append((pkg.parent, pkg.parent.name))
    return out


def plugin_violations(pkg_dir: Path, name: str) -> list[str]:
    problems = []
    for path in sorted(pkg_dir.rglob("*.py")):
        for line, module in _imports(path, _package_of(path, pkg_dir, name)):
            where = f"{path.relative_to(pkg_dir.parent)}:{line}"
            if module == name or module.startswith(name + "."):
                continue
            if module.startswith(("geovla_plugin", "geovla_adapter")):
                problems.append(f"{where}: imports another plugin/adapter ({module}); use the registries")
            elif module.startswith("geovla_core") and any(p.startswith("_") for p in module.split(".")[1:]):
                problems.append(f"{where}: imports the core's private module {module}")
    return problems


def private_name_imports(pkg_dir: Path) -> list[str]:
    """``from module import _name``: a module's private helper used by another module (give it a public home)."""
    problems = []
    for path in sorted(pkg_dir.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                names = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                if names:
                    problems.append(f"{path.relative_to(pkg_dir.parent)}:{node.lineno}: imports private {', '.join(names)} "
                                    f"from {'.' * node.level}{node.module or ''}")
    return problems


@pytest.mark.parametrize("pkg", _packages(), ids=lambda p: p[1])
def test_plugins_import_no_private_names_of_other_modules(pkg):
    assert private_name_imports(pkg[0]) == []


def test_core_layers_import_one_way_and_never_a_plugin():
    assert core_violations() == []


@pytest.mark.parametrize("pkg", _packages(), ids=lambda p: p[1])
def test_plugins_import_only_the_public_core_and_themselves(pkg):
    assert plugin_violations(*pkg) == []


def test_the_checks_catch_a_violation(tmp_path):
    """The rules fail on code that breaks them (so the tests above can fail)."""
    fake = tmp_path / "geovla_plugin_fake"
    fake.mkdir()
    (fake / "__init__.py").write_text("from geovla_core._builtin_plugins import BUILTIN_PLUGINS\n"
                                      "from geovla_plugin_other import x\n")
    assert len(plugin_violations(fake, "geovla_plugin_fake")) == 2
    (fake / "source.py").write_text("from .raw import _center\nfrom .raw import center as _c\n")
    assert len(private_name_imports(fake)) == 1
    imports = _imports(CORE / "maps" / "loading.py", "geovla_core.maps")
    assert all(m.split(".")[1] in FOUNDATION | {"maps"} for _, m in imports if m.startswith("geovla_core."))
    assert _layer_of("scenes") < _layer_of("recipe") < _layer_of("scoring")
