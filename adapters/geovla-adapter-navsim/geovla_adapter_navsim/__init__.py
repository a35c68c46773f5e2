"""NAVSIM v1.1 adapter for geovla."""
