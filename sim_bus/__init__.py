"""The simulated modular robot: prescribed-motion log synthesis (and, later, the closed-loop plant)."""

from __future__ import annotations

from mrr_contract.lazy import lazy_getattr

__all__ = [
    "AdditiveFault",
    "PlanarLink",
    "PrescribedMotion",
    "SineTrajectory",
    "synthesize_robot_log",
    "synthesize_two_link",
]

_WHERE = {name: "prescribed" for name in __all__}

__getattr__ = lazy_getattr(__name__, _WHERE)
