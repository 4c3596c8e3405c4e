"""The names the contract shares, defined once and dependency-free: fault kinds, event kinds, states.

The wire (:mod:`mrr_contract.wire`), the scenarios (:mod:`mrr_contract.scenario`), the plant
(:mod:`sim_bus.faults`) and the CLI's choices read them from here; importing this module costs
nothing, so the CLI can build its parser without loading pydantic.
"""

from __future__ import annotations

from typing import Literal, get_args

__all__ = [
    "DETECTOR_KINDS",
    "DETECTOR_STATES",
    "DIAGNOSED_KINDS",
    "DetectorKind",
    "DetectorState",
    "DiagnosedKind",
    "EVENT_KINDS",
    "EventKind",
    "FAULT_KINDS",
    "FaultKind",
    "ModuleState",
]

# the actuator faults of Section IV, and two more a study draws: a constant offset, a loss of gain
FaultKind = Literal["free_swing", "ramp", "saturation", "bias", "gain_loss"]
FAULT_KINDS: tuple[FaultKind, ...] = get_args(FaultKind)
# the detectors a module's settings may choose (docs/evaluation.md compares them): the paper's scheme; the same
# without adaptation; that with eq (30)'s computed bound and a fixed threshold; eq (17)'s acceleration-based
# residual; the generalized momentum observer of the whole chain (centralized: offline only)
DetectorKind = Literal["adaptive", "fixed_model", "bounded", "acceleration", "momentum"]
DETECTOR_KINDS: tuple[DetectorKind, ...] = get_args(DetectorKind)
# the detector's own states, as an agent reports them
DetectorState = Literal["converging", "monitoring", "fault"]
DETECTOR_STATES: tuple[DetectorState, ...] = get_args(DetectorState)
# a module's state in the supervisor's view: its agent's, or what the supervisor knows of its absence
ModuleState = Literal["converging", "monitoring", "fault", "removed", "missing", "gone", "unknown"]
# what the supervisor's history records
# what an agent's diagnosis of a flagged fault may say it is (module_agent.core.diagnosis); "unknown" when no
# signature explains half of the residual
DiagnosedKind = Literal["free_swing", "ramp", "saturation", "bias", "gain_loss", "unknown"]
DIAGNOSED_KINDS: tuple[DiagnosedKind, ...] = get_args(DiagnosedKind)
# what the supervisor's history records: presence, faults, their diagnosis and their role (a consequential
# alarm promoted to primary, or a primary found to follow another module's fault)
EventKind = Literal[
    "joined",
    "left",
    "fault",
    "stale",
    "recovered",
    "removed",
    "missing",
    "reset",
    "diagnosis",
    "primary",
    "consequential",
]
EVENT_KINDS: tuple[EventKind, ...] = get_args(EventKind)
