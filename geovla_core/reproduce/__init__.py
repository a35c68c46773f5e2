"""``geovla reproduce``: the paper's Tables 1-3 and its appendix-C probe under one fixed, resumable protocol."""

from .runner import ReproduceResult, Reproduction, Run, load_protocol, reproduce

__all__ = ["ReproduceResult", "Reproduction", "Run", "load_protocol", "reproduce"]
