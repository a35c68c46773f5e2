"""The map formats geovla-core reads itself, registered as built-in plugins through the ordinary
``geovla_register_map_sources`` hook (see ``geovla_core/_builtin_plugins.py``), as llm ships its default plugins.

Built in: CommonRoad XML and ASAM OpenDRIVE, both pure lxml, so the sample maps bundled with the core
(``geovla_core/data/maps``) are readable by what the core installs. Formats that need a heavy library
stay plugins (Lanelet2: ``geovla-plugin-lanelet2``, on the ``lanelet2`` wheel; nuPlan: ``geovla-plugin-nuplan``).
"""
