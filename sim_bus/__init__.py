"""The simulated modular robot: plant, controllers, actuator faults, sensors, the live bus; prescribed-motion logs.

``chain`` (the plant), ``simulate`` (the closed loop), ``live`` and ``service`` (the bus on Zenoh)
need the optional ``sim`` install (pinocchio) and are imported by name; this package exports the
numpy-only pieces: trajectories, fault outputs and the prescribed-motion generator.
"""

from __future__ import annotations

from mrr_contract.lazy import lazy_getattr

__all__ = [
    "ActuatorFaults",
    "AdditiveFault",
    "PlanarLink",
    "PrescribedMotion",
    "SineTrajectory",
    "synthesize_robot_log",
    "synthesize_two_link",
]

_WHERE = {
    "ActuatorFaults": "faults",
    "AdditiveFault": "prescribed",
    "PlanarLink": "prescribed",
    "PrescribedMotion": "prescribed",
    "SineTrajectory": "trajectory",
    "synthesize_robot_log": "prescribed",
    "synthesize_two_link": "prescribed",
}

__getattr__ = lazy_getattr(__name__, _WHERE)
