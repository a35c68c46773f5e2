"""Built-in plugin registering the Geo-QA generators through ``geovla_register_qa_generators``.

Each generator is registered under its category name (``lane``, ``geometry``, ..., ``dyn_motion``). A
plugin adds a generator the same way, e.g. an LLM-written variant of a category under its own name
with the same ``category`` attribute; ``geovla qa build --generators`` then picks it.
"""

from __future__ import annotations

from ..hookspecs import hookimpl


@hookimpl
def geovla_register_qa_generators(register) -> None:
    from .generators import builtin_generators

    for gen in builtin_generators():
        register(gen.category, gen, description=gen.description)
