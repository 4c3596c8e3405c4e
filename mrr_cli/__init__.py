"""The ``mrr`` command line (``mrr --help``, or ``python -m mrr_cli``)."""

from __future__ import annotations

from mrr_contract.lazy import lazy_getattr

__all__ = ["build_parser", "main"]

__getattr__ = lazy_getattr(__name__, {"build_parser": "main", "main": "main"})
