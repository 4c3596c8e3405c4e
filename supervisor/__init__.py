"""The supervisor: discovers module agents, aggregates their health, keeps the event history.

:mod:`supervisor.core` holds the rules (no transport, the clock passed in), :mod:`supervisor.history`
the durable history, :mod:`supervisor.service` the Zenoh wiring (``mrr supervisor``).
"""

from __future__ import annotations

from mrr_contract.lazy import lazy_getattr

__all__ = ["EventHistory", "Supervisor"]

__getattr__ = lazy_getattr(__name__, {"EventHistory": "history", "Supervisor": "core"})
