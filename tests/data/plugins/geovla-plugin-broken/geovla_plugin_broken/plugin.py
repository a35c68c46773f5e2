"""Fails at import, as a plugin with a missing dependency does."""
import geovla_missing_dependency  # noqa: F401  (does not exist on purpose)

geovla_api = ">=1.0,<2"
