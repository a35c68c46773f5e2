"""Modules inside geovla-core that register built-in features through the ordinary hooks.

Each entry is a module path with ``@hookimpl`` functions; it is loaded like any plugin (isolated,
listed by ``geovla plugins``), but needs no entry point and no ``geovla_api`` declaration.
"""

BUILTIN_PLUGINS: tuple[str, ...] = (
    "geovla_core.maps.formats.commonroad.plugin",  # the bundled sample maps are readable by the core alone
    "geovla_core.maps.formats.opendrive.plugin",
    "geovla_core.qa.plugin",
    "geovla_core.scoring.plugin",
)
