"""What every mrr-fdi package shares: configuration and scenario models, the wire (``wire``) and its
typed client (``client``), the friction model of eq (4)-(6) (``friction``), log formats, errors, the
Zenoh session helpers and the services' runtime.

Exports are loaded lazily (PEP 562) so that ``mrr_contract.errors`` and ``mrr_contract.friction``
can be imported by the numpy-only detector core without pulling in pydantic.
"""

from __future__ import annotations

from .lazy import lazy_getattr

__all__ = [
    "ConfigError",
    "DetectorConfig",
    "DetectorSettings",
    "LogFormatError",
    "ModuleConfig",
    "MrrError",
    "RobotConfig",
    "SampleError",
    "load_detector_config",
    "load_robot_config",
]

_WHERE = {
    "ConfigError": "errors",
    "LogFormatError": "errors",
    "MrrError": "errors",
    "SampleError": "errors",
    "DetectorConfig": "config",
    "DetectorSettings": "config",
    "ModuleConfig": "config",
    "RobotConfig": "config",
    "load_detector_config": "config",
    "load_robot_config": "config",
}

__getattr__ = lazy_getattr(__name__, _WHERE)
