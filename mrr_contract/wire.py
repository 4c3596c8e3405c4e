"""The wire contract of the distributed services: key expressions, messages, msgpack codec.

Documented for third-party publishers and dashboards in ``docs/protocol.md`` (a test holds the
two to each other); this module is its one definition in code. Keys live under
``<prefix>/<robot>/`` (default prefix ``mrr``); :data:`ROUTES` lists every one with what
travels on it:

    module/<id>/sample      put       SampleMsg        a module's samples (hardware, simulator, replayer)
    module/<id>/residual    put       ResidualMsg      its agent's residual, one per accepted sample
    module/<id>/residuals   put       ResidualBatchMsg its agent's residuals N at a time (--residual-batch N)
    module/<id>/health      put       HealthMsg        its agent's health, on change and as a heartbeat
    module/<id>/status      query     -> AgentStatus   the agent's configuration, state and counters
    module/<id>/reset       query     -> HealthMsg     clears the agent's latched fault
    agent/<id>              token                      liveliness of the module's agent
    supervisor/health       query     -> SupervisorHealth
    supervisor/events       query     EventsRequest -> EventList
    supervisor/event        put       EventMsg         each event once it is on disk
    supervisor              token                      liveliness of the supervisor
    sim/inject|plug|unplug|state  query                the simulated bus, reconfigured while it runs
    sim/topology            put       TopologyMsg      which modules are plugged, which removed on purpose

Every payload is a msgpack map and carries the Zenoh encoding :data:`ENCODING`. Severity levels
are those of ROS ``diagnostic_msgs`` (OK 0, WARN 1, ERROR 2, STALE 3).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from enum import IntEnum
from typing import Annotated, Any, Literal, TypeVar

import msgpack
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .config import DetectorSettings, ModuleConfig
from .errors import MrrError
from .kinds import (
    DETECTOR_STATES,
    DIAGNOSED_KINDS,
    EVENT_KINDS,
    DetectorState,
    DiagnosedKind,
    EventKind,
    FaultKind,
    ModuleState,
)
from .sample_rule import SAMPLE_KEYS, SampleRuleError, sample_values
from .scenario import FaultConfig

__all__ = [
    "AgentStatus",
    "DETECTOR_STATES",
    "DIAGNOSED_KINDS",
    "DetectorState",
    "DiagnosedKind",
    "DiagnosisMsg",
    "ENCODING",
    "EVENT_KINDS",
    "EventKind",
    "EventList",
    "EventMsg",
    "EventsRequest",
    "HealthMsg",
    "InjectReply",
    "InjectRequest",
    "KEY_TEMPLATES",
    "Keys",
    "Level",
    "ModuleState",
    "ModuleView",
    "PlugReply",
    "PlugRequest",
    "RESIDUAL_BATCH_COLUMNS",
    "RESIDUAL_BATCH_MAX",
    "ROUTES",
    "ResidualBatchMsg",
    "ResidualMsg",
    "Route",
    "SampleMsg",
    "SimReply",
    "SimState",
    "StateRequest",
    "SupervisorHealth",
    "TopologyMsg",
    "UnplugReply",
    "UnplugRequest",
    "WireError",
    "decode",
    "decode_request",
    "decode_sample",
    "decode_sample_fields",
    "describe_diagnosis",
    "encode",
    "encode_residual",
    "encode_residual_batch",
    "encode_sample_fields",
    "residuals_of",
]

PREFIX = "mrr"
# what every put and reply carries, so generic Zenoh tools (zenoh-cli, the REST plugin) know the bytes
ENCODING = "application/msgpack"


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


_NAME = re.compile(r"^[A-Za-z0-9_-]+$")

# every key under <prefix>/<robot>/, by the name Keys gives it; <id> is a module id
KEY_TEMPLATES: dict[str, str] = {
    "sample": "module/<id>/sample",
    "residual": "module/<id>/residual",
    "residuals": "module/<id>/residuals",
    "health": "module/<id>/health",
    "status": "module/<id>/status",
    "reset": "module/<id>/reset",
    "agent": "agent/<id>",
    "supervisor": "supervisor",
    "supervisor_health": "supervisor/health",
    "supervisor_events": "supervisor/events",
    "supervisor_event": "supervisor/event",
    "sim_inject": "sim/inject",
    "sim_plug": "sim/plug",
    "sim_unplug": "sim/unplug",
    "sim_state": "sim/state",
    "topology": "sim/topology",
}


class Keys:
    """Key expressions of one robot's services (the templates of :data:`KEY_TEMPLATES`)."""

    def __init__(self, robot: str, prefix: str = PREFIX) -> None:
        for what, value in (("robot", robot), ("prefix", prefix)):
            if not _NAME.match(value):
                raise ValueError(f"{what} {value!r}: use letters, digits, '_' and '-' only")
        self.robot = robot
        self.base = f"{prefix}/{robot}"

    def key(self, name: str, module: int | str | None = None) -> str:
        """The key ``name`` of :data:`KEY_TEMPLATES`, for ``module`` (an id or ``*``) where it has one."""
        template = KEY_TEMPLATES[name]
        if "<id>" in template:
            if module is None:
                raise ValueError(f"key {name!r} needs a module id")
            template = template.replace("<id>", str(module))
        return f"{self.base}/{template}"

    def sample(self, module: int | str) -> str:
        return self.key("sample", module)

    def residual(self, module: int | str) -> str:
        return self.key("residual", module)

    def residuals(self, module: int | str) -> str:
        """A module's residuals batched (:class:`ResidualBatchMsg`), beside ``residual``'s one at a time."""
        return self.key("residuals", module)

    def health(self, module: int | str) -> str:
        return self.key("health", module)

    def status(self, module: int | str) -> str:
        return self.key("status", module)

    def reset(self, module: int | str) -> str:
        return self.key("reset", module)

    def agent(self, module: int | str) -> str:
        return self.key("agent", module)

    @property
    def all_agents(self) -> str:
        return self.agent("*")

    @property
    def all_health(self) -> str:
        return self.health("*")

    @property
    def supervisor(self) -> str:
        return self.key("supervisor")

    @property
    def supervisor_health(self) -> str:
        return self.key("supervisor_health")

    @property
    def supervisor_events(self) -> str:
        return self.key("supervisor_events")

    @property
    def supervisor_event(self) -> str:
        """Live stream: each event as the supervisor records it."""
        return self.key("supervisor_event")

    def sim(self, name: Literal["inject", "plug", "unplug", "state", "topology"]) -> str:
        """The simulated bus's keys: ``inject``, ``plug``, ``unplug``, ``state`` (queries), ``topology``."""
        return self.key("topology" if name == "topology" else f"sim_{name}")

    def module_of(self, key: str) -> int | None:
        """The module id in a ``module/<id>/...`` or ``agent/<id>`` key of this robot, else ``None``."""
        rest = key[len(self.base) + 1 :] if key.startswith(self.base + "/") else ""
        parts = rest.split("/")
        if len(parts) >= 2 and parts[0] in ("module", "agent") and parts[1].isdigit():
            return int(parts[1])
        return None


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


# a sample may hold NaN (the agent counts it as non_finite); every other message is finite
Number = Annotated[float, Field(allow_inf_nan=True)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
ModuleId = Annotated[int, Field(ge=1)]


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
    t: Finite = Field(description="the sample's time [s]")
    seq: int = Field(description="the sample's seq")
    e: Finite = Field(description="prediction error of eq (25) [Nm]")
    threshold: Finite = Field(description="threshold of eq (53) or (31) [Nm]")
    fault: bool = Field(description="D(e) of this sample, not latched")
    tau_f: Finite = Field(description="filtered torque command, eq (18) [Nm]")
    tau_f_hat: Finite = Field(description="filtered torque estimate, eq (32) [Nm]")
    theta_hat: list[Finite] = Field(description="the estimate (B, Fc, Fs, Ftau) of eq (33)")


# the most residuals one ResidualBatchMsg carries (an agent's --residual-batch is at most this)
RESIDUAL_BATCH_MAX = 1000

# a ResidualBatchMsg's per-residual columns, in ResidualMsg's order (theta_hat a list of lists)
RESIDUAL_BATCH_COLUMNS = ("t", "seq", "e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat")


class ResidualBatchMsg(_Msg):
    """An agent's residuals of consecutive accepted samples, N at a time (``mrr agent --residual-batch N``): each
    field a column, entry ``k`` of every column the residual of one sample (what its :class:`ResidualMsg` holds).

    A batch goes out when it holds N, when a sample's flag differs from the sample's before (that sample ends
    it, so a flag is never late), and at each heartbeat with what it holds.
    """

    module: int
    t: list[Finite] = Field(description="each sample's time [s], in the samples' order")
    seq: list[Annotated[int, Field(ge=0)]] = Field(description="each sample's seq, increasing (gaps: samples lost)")
    e: list[Finite] = Field(description="prediction error of eq (25) [Nm]")
    threshold: list[Finite] = Field(description="threshold of eq (53) or (31) [Nm]")
    fault: list[bool] = Field(description="D(e) of each sample, not latched")
    tau_f: list[Finite] = Field(description="filtered torque command, eq (18) [Nm]")
    tau_f_hat: list[Finite] = Field(description="filtered torque estimate, eq (32) [Nm]")
    theta_hat: list[list[Finite]] = Field(description="each sample's estimate (B, Fc, Fs, Ftau) of eq (33)")

    @model_validator(mode="after")
    def _columns(self) -> ResidualBatchMsg:
        n = len(self.t)
        if not 1 <= n <= RESIDUAL_BATCH_MAX:
            raise ValueError(f"t: {n} residuals; a batch holds 1 to {RESIDUAL_BATCH_MAX}")
        for name in RESIDUAL_BATCH_COLUMNS[1:]:
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: {len(getattr(self, name))} entries for the {n} of t")
        if any(b <= a for a, b in zip(self.seq, self.seq[1:], strict=False)):
            raise ValueError("seq: not increasing")
        return self

    def residuals(self) -> list[ResidualMsg]:
        """The batch as one :class:`ResidualMsg` per sample, in order (already checked: not validated again)."""
        columns = [getattr(self, name) for name in RESIDUAL_BATCH_COLUMNS]
        return [
            ResidualMsg.model_construct(module=self.module, **dict(zip(RESIDUAL_BATCH_COLUMNS, row, strict=True)))
            for row in zip(*columns, strict=True)
        ]


def residuals_of(msg: ResidualMsg | ResidualBatchMsg) -> list[ResidualMsg]:
    """The residuals a message carries, one or a batch's, in order (a reader of both keys)."""
    return [msg] if isinstance(msg, ResidualMsg) else msg.residuals()


class DiagnosisMsg(_Msg):
    """What a latched fault looks like from its module's own residual (``module_agent.core.diagnose``)."""

    kind: DiagnosedKind = Field(description="free_swing, ramp, saturation, bias, gain_loss or unknown")
    onset: Finite = Field(description="estimated start of the fault, sample time [s]")
    zeta: Finite = Field(description="the actuator's output error tau_a - tau_cmd at the end of the fit [Nm]")
    zeta_ci: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = Field(
        description="half-width of zeta's 95 % interval [Nm] (white noise assumed); none when it has no bound"
    )
    parameter: Finite = Field(
        description="the kind's parameter: bias [Nm], ramp rate [Nm/s], gain [-], saturation level [Nm]"
    )
    explained: Annotated[float, Field(ge=0.0, le=1.0)] = Field(description="share of the residual the fit explains")
    ended: bool = Field(description="the residual went back to what the fault-free model predicts (still latched)")
    end: Finite | None = Field(default=None, description="estimated end of the fault, when ended [s]")
    onset_earliest: Finite | None = Field(
        default=None,
        description="the earliest onset the samples cannot tell from `onset` [s]; none when they do not bound it from "
        "below (or from an agent before issue 21)",
    )
    onset_latest: Finite | None = Field(
        default=None, description="the latest onset the samples cannot tell from `onset` [s] (an older agent: none)"
    )


# an onset interval wider than this is said in a diagnosis's line [s]
ONSET_SHOWN = 0.02

_PARAMETER = {
    "bias": "step {:+.3g} Nm",
    "ramp": "rate {:+.3g} Nm/s",
    "gain_loss": "gain {:.2f}",
    "saturation": "level {:.3g} Nm",
}


def describe_diagnosis(d: DiagnosisMsg | None, flagged: float | None, full: bool = True) -> str:
    """One line for people: kind, since when, how big, whether it ended; ``full`` adds its parameter and fit.

    ``d`` is a :class:`DiagnosisMsg` or anything with its attributes (the core's ``Diagnosis``).
    """
    at = f"flagged at {flagged:.3f} s" if flagged is not None else "flagged"
    if d is None:
        return f"{at}; no diagnosis yet"
    kind = "free-swinging" if d.kind == "free_swing" else d.kind.replace("_", " ")
    text = f"{kind} since {d.onset:.3f} s"
    lo, hi = getattr(d, "onset_earliest", None), getattr(d, "onset_latest", None)
    if hi is not None and math.isfinite(hi) and (lo is None or not math.isfinite(lo) or hi - lo > ONSET_SHOWN):
        # the samples cannot tell the onset closer than this: said, so that nobody reads 1 ms into it
        text += f" (somewhere in {lo:.3f}-{hi:.3f} s)" if lo is not None and math.isfinite(lo) else f" (by {hi:.3f} s)"
    text += f", zeta about {d.zeta:+.3g} Nm"
    if full:
        text += f" ({_PARAMETER[d.kind].format(d.parameter)})" if d.kind in _PARAMETER else ""
        text += f", {100 * d.explained:.0f} % of the residual explained"
    if d.ended and d.end is not None:
        text += f"; ended at about {d.end:.3f} s"
    return f"{text} ({at})"


class HealthMsg(_Msg):
    """An agent's health (published on change and as a heartbeat)."""

    module: int
    level: Annotated[int, Field(ge=0, le=3)] = Field(description="Level: OK 0, WARN 1, ERROR 2, STALE 3")
    state: DetectorState
    message: str
    stamp: Finite = Field(description="wall clock of the agent when published [s since epoch]")
    last_t: Finite | None = Field(default=None, description="time of the last accepted sample [s]")
    fault_latched: bool = False
    detection_time: Finite | None = Field(default=None, description="sample time the latched fault was flagged [s]")
    samples: int = 0
    missed: int = Field(default=0, description="seq numbers skipped between accepted samples since the agent started")
    rejected: dict[str, int] = Field(default_factory=dict)
    last_flag_t: Finite | None = Field(
        default=None, description="time of the latest sample whose own flag D(e) was raised since the latch [s]"
    )
    longest_flag: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] = Field(
        default=0.0,
        description="the longest flag episode since the latch (flags less than 0.5 s apart), first to last [s]",
    )
    diagnosis: DiagnosisMsg | None = Field(default=None, description="the latched fault's diagnosis, once made")
    lag: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = Field(
        default=None,
        description="how far behind its publisher the agent handled samples since the last report: the largest "
        "handling time less the sample's Zenoh timestamp [s]; null when no sample since carried a timestamp",
    )
    missed_recent: int = Field(default=0, ge=0, description="seq numbers skipped since the last report")


class AgentStatus(_Msg):
    """Reply of ``module/<id>/status``."""

    module: int
    robot: str
    module_config: ModuleConfig = Field(description="the robot file's entry for the module")
    detector_settings: DetectorSettings = Field(description="the detector settings in force")
    health: HealthMsg
    theta_hat: list[Finite]
    t_elapsed: Finite = Field(description="time since the detector's first sample [s]")


class ModuleView(_Msg):
    """The supervisor's view of one module."""

    module: int
    level: Annotated[int, Field(ge=0, le=3)]
    state: ModuleState
    message: str
    present: bool = Field(description="its agent's liveliness token is there")
    expected: bool = Field(description="the supervisor was told to expect it")
    fault_latched: bool = False
    detection_time: Finite | None = None
    last_seen_age: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = Field(
        default=None, description="how long before the reply's stamp the module's last health came [s]"
    )
    diagnosis: DiagnosisMsg | None = Field(default=None, description="its agent's diagnosis of the latched fault")
    consequential_of: ModuleId | None = Field(
        default=None, description="the module whose fault this alarm follows (WARN); none for a primary fault"
    )


class SupervisorHealth(_Msg):
    """Reply of ``supervisor/health``: worst child wins."""

    robot: str
    level: Annotated[int, Field(ge=0, le=3)]
    message: str
    stamp: Finite = Field(description="wall clock of the supervisor [s since epoch]")
    modules: list[ModuleView]
    rejected: dict[str, int] = Field(default_factory=dict, description="messages the supervisor refused, by kind")


class EventMsg(_Msg):
    """One entry of the supervisor's event history."""

    seq: int
    stamp: Finite = Field(description="wall clock of the supervisor [s since epoch]")
    kind: EventKind
    module: int
    detail: str = ""
    detection_time: Finite | None = None
    t: Finite | None = Field(
        default=None,
        description="the robot's sample time when recorded [s]: the module's last accepted sample (its health's "
        "last_t), else the one the latest health of any module reported; null before any health",
    )
    diagnosis: DiagnosisMsg | None = Field(default=None, description="on fault and diagnosis events, once known")
    consequential_of: ModuleId | None = Field(
        default=None, description="on fault and consequential events: the module whose fault this one follows"
    )


class EventsRequest(_Msg):
    """Payload of a ``supervisor/events`` query (none: the whole history)."""

    since: Annotated[int, Field(ge=0)] = Field(default=0, description="only events with a larger seq")


class EventList(_Msg):
    """Reply of ``supervisor/events``: the history, oldest first."""

    events: list[EventMsg]


class TopologyMsg(_Msg):
    """``sim/topology``: the chain as the bus (or a robot's driver) sees it."""

    modules: list[ModuleId] = Field(description="ids plugged, base first")
    unplugged: list[ModuleId] = Field(default_factory=list, description="ids removed on purpose")


class InjectRequest(_Msg):
    """``sim/inject``: an actuator fault on a plugged module, from ``at`` (absolute) or ``in`` seconds from now."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_by_name=True, validate_by_alias=True)

    module: ModuleId
    kind: FaultKind
    at: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = Field(
        default=None, description="onset, simulated time [s]"
    )
    in_: Annotated[float, Field(ge=0.0, allow_inf_nan=False)] | None = Field(
        default=None, alias="in", description="onset, simulated seconds from now [s]"
    )
    for_: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = Field(
        default=None, alias="for", description="duration [s]; none for a lasting fault"
    )
    rate: Annotated[float, Field(allow_inf_nan=False)] = Field(default=1.0, description="ramp rate [Nm/s]")
    level: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = Field(
        default=None, description="saturation level [Nm]"
    )
    size: Finite = Field(default=0.0, description="bias: what the output lacks [Nm]")
    gain: Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)] = Field(
        default=0.5, description="gain_loss: the fraction of the command delivered"
    )

    @model_validator(mode="after")
    def _one_onset(self) -> InjectRequest:
        if self.at is not None and self.in_ is not None:
            raise ValueError("give the onset as 'at' or 'in', not both")
        return self


class SimReply(_Msg):
    """What the simulated bus answers to a request: ``ok``, or the reason it refused."""

    ok: bool = True
    error: str | None = Field(default=None, description="why the request was refused")


class InjectReply(SimReply):
    """Reply of ``sim/inject``."""

    fault: FaultConfig | None = Field(default=None, description="the fault as scheduled")


class PlugRequest(_Msg):
    """``sim/plug`` (an empty map): the next module of the inventory joins at the tip."""


class PlugReply(SimReply):
    """Reply of ``sim/plug``."""

    module: int | None = Field(default=None, description="the module plugged")
    modules: list[int] = Field(default_factory=list, description="the chain now")


class UnplugRequest(_Msg):
    """``sim/unplug``: the distal module comes off."""

    module: ModuleId


class UnplugReply(SimReply):
    """Reply of ``sim/unplug``."""

    modules: list[int] = Field(default_factory=list, description="the chain now")


class StateRequest(_Msg):
    """``sim/state`` (an empty map)."""


class SimState(_Msg):
    """Reply of ``sim/state``."""

    t: Finite = Field(description="simulated time [s]")
    modules: list[int] = Field(description="the chain, base first")
    faults: list[FaultConfig] = Field(description="every fault injected or scheduled")


@dataclass(frozen=True)
class Route:
    """One key of the protocol and what travels on it.

    ``kind``: ``put`` (``message`` is what is put), ``query`` (``message`` is the request's payload, ``None``
    for no payload, and ``reply`` the answer) or ``token`` (liveliness, no payload).
    """

    key: str
    kind: Literal["put", "query", "token"]
    message: type[_Msg] | None = None
    reply: type[_Msg] | None = None


ROUTES: tuple[Route, ...] = (
    Route(KEY_TEMPLATES["sample"], "put", SampleMsg),
    Route(KEY_TEMPLATES["residual"], "put", ResidualMsg),
    Route(KEY_TEMPLATES["residuals"], "put", ResidualBatchMsg),
    Route(KEY_TEMPLATES["health"], "put", HealthMsg),
    Route(KEY_TEMPLATES["status"], "query", None, AgentStatus),
    Route(KEY_TEMPLATES["reset"], "query", None, HealthMsg),
    Route(KEY_TEMPLATES["agent"], "token"),
    Route(KEY_TEMPLATES["supervisor"], "token"),
    Route(KEY_TEMPLATES["supervisor_health"], "query", None, SupervisorHealth),
    Route(KEY_TEMPLATES["supervisor_events"], "query", EventsRequest, EventList),
    Route(KEY_TEMPLATES["supervisor_event"], "put", EventMsg),
    Route(KEY_TEMPLATES["sim_inject"], "query", InjectRequest, InjectReply),
    Route(KEY_TEMPLATES["sim_plug"], "query", PlugRequest, PlugReply),
    Route(KEY_TEMPLATES["sim_unplug"], "query", UnplugRequest, UnplugReply),
    Route(KEY_TEMPLATES["sim_state"], "query", StateRequest, SimState),
    Route(KEY_TEMPLATES["topology"], "put", TopologyMsg),
)

M = TypeVar("M", bound=BaseModel)


def encode(msg: BaseModel) -> bytes:
    """msgpack bytes of a message (fields under their wire names)."""
    out: bytes = msgpack.packb(msg.model_dump(mode="python", by_alias=True), use_bin_type=True)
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


def decode_request(cls: type[M], payload: bytes | None) -> M:
    """A query's payload as a ``cls`` request; a query without one asks with an empty map.

    Raises:
        WireError: as :func:`decode`.
    """
    return decode(cls, payload) if payload else decode(cls, b"\x80")


_SAMPLE_KEYS = frozenset(SAMPLE_KEYS)
_isfinite = math.isfinite


def decode_sample_fields(payload: bytes) -> tuple[float, int, float, float, float, float]:
    """The hot path of :func:`decode_sample`: ``(t, seq, q, qd, tau_cmd, tau_s)`` without building a model.

    The rule of :mod:`mrr_contract.sample_rule`, as :func:`decode_sample` has it (a test holds them equal);
    raises :class:`WireError` (``not_msgpack``, or the rule's reason).
    """
    try:
        d = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as exc:
        raise WireError("not_msgpack", f"{type(exc).__name__}: {exc}") from None
    # the usual sample, a map of the six keys with five finite floats, in one pass (every agent's every sample
    # passes here); anything else goes to the rule (mrr_contract.sample_rule), which says why it is not one
    if type(d) is dict and d.keys() == _SAMPLE_KEYS:
        seq, t, q, qd, tau_cmd, tau_s = d["seq"], d["t"], d["q"], d["qd"], d["tau_cmd"], d["tau_s"]
        if (
            type(seq) is int
            and seq >= 0
            and type(t) is float
            and type(q) is float
            and type(qd) is float
            and type(tau_cmd) is float
            and type(tau_s) is float
            and _isfinite(t)
            and _isfinite(q)
            and _isfinite(qd)
            and _isfinite(tau_cmd)
            and _isfinite(tau_s)
        ):
            return t, seq, q, qd, tau_cmd, tau_s
    try:
        return sample_values(d)
    except SampleRuleError as exc:
        raise WireError(exc.kind, exc.detail) from None


def encode_sample_fields(t: float, seq: int, q: float, qd: float, tau_cmd: float, tau_s: float) -> bytes:
    """The bytes of a :class:`SampleMsg` without building the model (a bridge's per-sample path); what
    :func:`decode_sample_fields` reads back."""
    out: bytes = msgpack.packb({"t": t, "seq": seq, "q": q, "qd": qd, "tau_cmd": tau_cmd, "tau_s": tau_s})
    return out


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


def encode_residual_batch(module: int, rows: list[tuple[Any, ...]]) -> bytes:
    """The bytes of a :class:`ResidualBatchMsg` of ``rows``, each :func:`encode_residual`'s arguments after
    ``module`` (``t, seq, e, threshold, fault, tau_f, tau_f_hat, theta_hat``), without building the model."""
    columns = zip(*rows, strict=True)
    out: bytes = msgpack.packb({"module": module, **dict(zip(RESIDUAL_BATCH_COLUMNS, columns, strict=True))})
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
