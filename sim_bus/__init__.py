"""The simulated modular robot: closed-loop plant, controllers, faults, sensors; Section IV; prescribed-motion logs.

The plant modules (``chain``, ``simulate``, ``reproduce``) need the optional ``sim`` install (pinocchio,
matplotlib) and are imported by name; this package exports only the numpy-only prescribed-motion generator.
"""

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
