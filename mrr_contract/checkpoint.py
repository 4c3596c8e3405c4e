"""An agent's checkpoint file as a model: checked whole before an agent resumes from any of it.

The file is JSON (``module_agent.checkpoint`` writes and reads it); these models say what each field may hold,
so a checkpoint with one bad field is refused with that field named, and the monitor it was meant for is left as
it was.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from ._fields import _Model
from .wire import DiagnosisMsg

__all__ = ["AgentCheckpoint", "CHECKPOINT_VERSION", "MonitorCheckpoint"]

CHECKPOINT_VERSION = 1


class MonitorCheckpoint(_Model):
    """What a module's monitor keeps beside its detector: counters, the last sample, the latch."""

    samples: int = Field(ge=0, description="samples accepted")
    missed: int = Field(ge=0, description="samples never received (gaps in seq)")
    last_seq: int | None = Field(ge=0, description="the seq of the last accepted sample")
    last_t: float | None = Field(description="the time of the last accepted sample [s]")
    fault_latched: bool
    detection_time: float | None = Field(description="the sample time the latched fault was flagged [s]")
    rejected: dict[str, Annotated[int, Field(ge=0)]] = Field(description="samples refused, per reason")
    last_flag_t: float | None = Field(description="the time of the last flagged sample [s]")
    longest_flag: float = Field(ge=0.0, description="the longest flag episode of the latch [s]")
    diagnosis: DiagnosisMsg | None


class AgentCheckpoint(_Model):
    """The whole file: whose it is, when it was saved, the detector's state and the monitor's."""

    version: Literal[1]
    module: int
    robot: str
    config_sha256: str
    saved: float = Field(description="wall clock when written [s]")
    detector: dict[str, Any] = Field(description="the detector's snapshot (its restore checks it)")
    monitor: MonitorCheckpoint
