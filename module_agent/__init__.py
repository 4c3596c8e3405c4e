"""The per-module fault detection agent: detector core, the agent's logic and service, offline detection over logs.

``module_agent.core`` is the pure numerical core (numpy only); ``factory`` builds a module's
detector from the configuration, ``monitor`` is the agent's logic without transport, ``service``
the ``mrr agent`` process, ``offline`` and ``replay`` ``mrr detect`` and ``mrr calibrate``. Exports
here load lazily so that importing the core never pulls in the service layer.
"""

from __future__ import annotations

from mrr_contract.lazy import lazy_getattr

__all__ = [
    "BatchFaultDetector",
    "Detector",
    "DetectorParams",
    "FaultDetector",
    "ModuleModel",
]

_WHERE = {name: "core" for name in __all__}

__getattr__ = lazy_getattr(__name__, _WHERE)
