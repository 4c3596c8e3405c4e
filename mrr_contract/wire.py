"""The wire contract of the distributed services: key expressions, messages, msgpack codec.

Documented for third-party publishers in ``docs/protocol.md``; this module is its one
definition in code. Keys live under ``<prefix>/<robot>/`` (default prefix ``mrr``):

    module/<id>/sample      a module's samples (its hardware, the simulator, a log replayer)
    module/<id>/residual    its agent's residual stream, one message per accepted sample
    module/<id>/health      its agent's health, on change and as a heartbeat
    module/<id>/status      queryable: the agent's configuration, state and counters
    module/<id>/reset       queryable: clears the agent's latched fault
    agent/<id>              liveliness token of the module's agent
    supervisor/health       queryable: the aggregated health
    supervisor/events       queryable: the event history
    supervisor/event        each event as it is recorded (live stream)
    supervisor              liveliness token of the supervisor
    sim/...                 the simulated bus: inject, plug, unplug, state (queries), topology

Every payload is a msgpack map, but for the ``supervisor/events`` reply, a JSON list. Severity
levels are those of ROS ``diagnostic_msgs`` (OK 0, WARN 1, ERROR 2, STALE 3).
"""

from __future__ import annotations

import math
import re
from enum import IntEnum
from typing import Annotated, Any, Literal, TypeVar

import msgpack
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import MrrError

__all__ = [
    "AgentStatus",
    "DetectorState",
    "EventMsg",
    "HealthMsg",
    "Keys",
    "Level",
    "ModuleView",
    "ResidualMsg",
    "SampleMsg",
    "SupervisorHealth",
    "WireError",
    "decode",
    "decode_sample",
    "decode_sample_fields",
    "encode",
    "encode_residual",
]

PREFIX = "mrr"


class WireError(MrrError, ValueError):
    """A payload that is not a valid message; ``kind`` says which way (counted by the receivers).

    Kinds: ``not_msgpack``, ``malformed`` (not a map, a field missing, extra or of the wrong
    type), ``non_finite`` (NaN or an infinity in a number).
    """

    def __init__(self, kind: str, detail: str) -> None:
        self.kind = kind
        self.detail = detail
        super().__init__(f"{kind}: {detail}")


class Level(IntEnum):
    """ROS ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


DetectorState = Literal["converging", "monitoring", "fault"]

_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


class Keys:
    """Key expressions of one robot's services."""

    def __init__(self, robot: str, prefix: str = PREFIX) -> None:
        for what, value in (("robot", robot), ("prefix", prefix)):
            if not _NAME.match(value):
                raise ValueError(f"{what} {value!r}: use letters, digits, '_' and '-' only")
        self.base = f"{prefix}/{robot}"

    def sample(self, module: int) -> str:
        return f"{self.base}/module/{module}/sample"

    def residual(self, module: int) -> str:
        return f"{self.base}/module/{module}/residual"

    def health(self, module: int | str) -> str:
        return f"{self.base}/module/{module}/health"

    def status(self, module: int | str) -> str:
        return f"{self.base}/module/{module}/status"

    def reset(self, module: int | str) -> str:
        return f"{self.base}/module/{module}/reset"

    def agent(self, module: int | str) -> str:
        return f"{self.base}/agent/{module}"

    @property
    def all_agents(self) -> str:
        return self.agent("*")

    @property
    def all_health(self) -> str:
        return self.health("*")

    def sim(self, name: str) -> str:
        """The simulated bus's keys: ``inject``, ``plug``, ``unplug``, ``state`` (queries), ``topology``."""
        return f"{self.base}/sim/{name}"

    @property
    def supervisor(self) -> str:
        return f"{self.base}/supervisor"

    @property
    def supervisor_health(self) -> str:
        return f"{self.base}/supervisor/health"

    @property
    def supervisor_events(self) -> str:
        return f"{self.base}/supervisor/events"

    @property
    def supervisor_event(self) -> str:
        """Live stream: each event as the supervisor records it."""
        return f"{self.base}/supervisor/event"

    def module_of(self, key: str) -> int | None:
        """The module id in a ``module/<id>/...`` or ``agent/<id>`` key of this robot, else ``None``."""
        rest = key[len(self.base) + 1 :] if key.startswith(self.base + "/") else ""
        parts = rest.split("/")
        if len(parts) >= 2 and parts[0] in ("module", "agent") and parts[1].isdigit():
            return int(parts[1])
        return None


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


Number = Annotated[float, Field(allow_inf_nan=True)]


class SampleMsg(_Msg):
    """What a module publishes each sample (units as in the ``mrr detect`` log)."""

    t: Number = Field(description="sample time [s]")
    seq: Annotated[int, Field(ge=0)] = Field(description="sample counter, +1 per sample")
    q: Number = Field(description="joint angle [rad]")
    qd: Number = Field(description="joint velocity [rad/s]")
    tau_cmd: Number = Field(description="motor torque command, rotor side [Nm]")
    tau_s: Number = Field(description="joint torque sensor, link side [Nm]")


class ResidualMsg(_Msg):
    """An agent's output for one accepted sample."""

    module: int
    t: float
    seq: int
    e: float
    threshold: float
    fault: bool = Field(description="D(e) of this sample, not latched")
    tau_f: float
    tau_f_hat: float
    theta_hat: list[float]


class HealthMsg(_Msg):
    """An agent's health (published on change and as a heartbeat)."""

    module: int
    level: Annotated[int, Field(ge=0, le=3)] = Field(description="Level: OK 0, WARN 1, ERROR 2, STALE 3")
    state: DetectorState
    message: str
    stamp: float = Field(description="wall clock of the agent when published [s since epoch]")
    last_t: float | None = Field(default=None, description="time of the last accepted sample [s]")
    fault_latched: bool = False
    detection_time: float | None = Field(default=None, description="sample time the latched fault was flagged [s]")
    samples: int = 0
    missed: int = Field(default=0, description="seq numbers skipped between accepted samples since the agent started")
    rejected: dict[str, int] = Field(default_factory=dict)


class AgentStatus(_Msg):
    """Reply of ``module/<id>/status``."""

    module: int
    robot: str
    module_config: dict[str, Any]
    detector_settings: dict[str, Any]
    health: HealthMsg
    theta_hat: list[float]
    t_elapsed: float


class ModuleView(_Msg):
    """The supervisor's view of one module."""

    module: int
    level: int
    state: str
    message: str
    present: bool
    expected: bool
    fault_latched: bool = False
    detection_time: float | None = None
    last_seen: float | None = Field(default=None, description="wall clock of the last health received [s]")


class SupervisorHealth(_Msg):
    """Reply of ``supervisor/health``: worst child wins."""

    robot: str
    level: int
    message: str
    stamp: float
    modules: list[ModuleView]


class EventMsg(_Msg):
    """One entry of the supervisor's event history."""

    seq: int
    stamp: float = Field(description="wall clock of the supervisor [s since epoch]")
    kind: Literal["joined", "left", "fault", "stale", "recovered", "removed", "missing", "reset"]
    module: int
    detail: str = ""
    detection_time: float | None = None


M = TypeVar("M", bound=_Msg)


def encode(msg: _Msg) -> bytes:
    """msgpack bytes of a message."""
    out: bytes = msgpack.packb(msg.model_dump(mode="python"), use_bin_type=True)
    return out


def decode(cls: type[M], payload: bytes) -> M:
    """Parse ``payload`` as a ``cls`` message.

    Raises:
        WireError: with ``kind`` ``not_msgpack`` or ``malformed``.
    """
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types for bad bytes
        raise WireError("not_msgpack", f"{type(exc).__name__}: {exc}") from None
    if not isinstance(data, dict):
        raise WireError("malformed", f"expected a map, got {type(data).__name__}")
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        where = ".".join(str(p) for p in first["loc"]) or "<map>"
        raise WireError("malformed", f"{where}: {first['msg']}") from None


_SAMPLE_KEYS = frozenset(("t", "seq", "q", "qd", "tau_cmd", "tau_s"))
_isfinite = math.isfinite


def decode_sample_fields(payload: bytes) -> tuple[float, int, float, float, float, float]:
    """The hot path of :func:`decode_sample`: ``(t, seq, q, qd, tau_cmd, tau_s)`` without building a model.

    Same acceptance rules as :func:`decode_sample` (a test holds them equal); raises :class:`WireError`.
    """
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:
        raise WireError("not_msgpack", f"{type(exc).__name__}: {exc}") from None
    if type(d) is not dict:
        raise WireError("malformed", f"expected a map, got {type(d).__name__}")
    if d.keys() != _SAMPLE_KEYS:
        missing = sorted(_SAMPLE_KEYS - d.keys())
        extra = sorted(map(str, d.keys() - _SAMPLE_KEYS))
        raise WireError("malformed", f"missing {missing}" if missing else f"unknown key(s) {extra}")
    seq = d["seq"]
    if type(seq) is not int or seq < 0:
        raise WireError("malformed", f"seq: must be an integer >= 0, got {seq!r}")
    values = []
    for name in ("t", "q", "qd", "tau_cmd", "tau_s"):
        v = d[name]
        tv = type(v)
        if tv is not float:
            if tv is not int:
                raise WireError("malformed", f"{name}: must be a number, got {type(v).__name__}")
            v = float(v)
        values.append(v)
    t, q, qd, tau_cmd, tau_s = values
    if not (_isfinite(t) and _isfinite(q) and _isfinite(qd) and _isfinite(tau_cmd) and _isfinite(tau_s)):
        raise WireError("non_finite", f"seq {seq}: NaN or infinity in t, q, qd, tau_cmd or tau_s")
    return t, seq, q, qd, tau_cmd, tau_s


def encode_residual(
    module: int,
    t: float,
    seq: int,
    e: float,
    threshold: float,
    fault: bool,
    tau_f: float,
    tau_f_hat: float,
    theta_hat: tuple[float, ...],
) -> bytes:
    """The bytes of a :class:`ResidualMsg` without building the model (the agent's per-sample path)."""
    out: bytes = msgpack.packb(
        {
            "module": module,
            "t": t,
            "seq": seq,
            "e": e,
            "threshold": threshold,
            "fault": fault,
            "tau_f": tau_f,
            "tau_f_hat": tau_f_hat,
            "theta_hat": list(theta_hat),
        }
    )
    return out


def decode_sample(payload: bytes) -> SampleMsg:
    """Parse a module sample; integers are accepted for the float fields.

    Raises:
        WireError: ``not_msgpack``, ``malformed`` or ``non_finite``.
    """
    msg = decode(SampleMsg, payload)
    if not all(math.isfinite(v) for v in (msg.t, msg.q, msg.qd, msg.tau_cmd, msg.tau_s)):
        raise WireError("non_finite", f"seq {msg.seq}: NaN or infinity in t, q, qd, tau_cmd or tau_s")
    return msg
