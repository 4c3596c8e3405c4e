"""The simulated modular robot: prescribed-motion log synthesis (and, later, the closed-loop plant)."""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "AdditiveFault",
    "PlanarLink",
    "PrescribedMotion",
    "SineTrajectory",
    "synthesize_robot_log",
    "synthesize_two_link",
]

_WHERE = {name: "prescribed" for name in __all__}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
