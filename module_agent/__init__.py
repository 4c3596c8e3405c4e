"""The per-module fault detection agent: detector core, offline detection over logs.

``module_agent.core`` is the pure numerical core (numpy only). Exports here load
lazily so that importing the core never pulls in the service layer.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "BatchFaultDetector",
    "DetectorParams",
    "FaultDetector",
    "ModuleModel",
]

_WHERE = {name: "core" for name in __all__}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
