"""``mrr foxglove``: the robot's keys on the Foxglove WebSocket protocol, as JSON messages with JSON schemas.

One Zenoh session and one Foxglove server (foxglove-sdk) in one process. Subscribers on the robot's keys
turn every put into a message on its topic (:func:`mrr_contract.channels.translate`:
``mrr/paper_two_link/module/1/residual`` -> ``/module/1/residual``), logged with the time it was received
[ns since epoch]. A module's channels are created with its first health (or the first message on their
topic), so they appear when it is plugged (the robot's ``/supervisor/event``, ``/supervisor/log`` and
``/rejected`` are there from the start). The supervisor's aggregated health is a query: it is asked twice
a second and its answer logged on ``/supervisor/health``. A few derived channels make Foxglove's panels easy to set up
(``configs/foxglove/mrr_layout.json`` uses them):

- ``/module/<id>/sample``: ``SampleMsg``, as the module put it (1 kHz; ``decimate``);
- ``/module/<id>/residual``: ``ResidualMsg``, ``e``, ``threshold``, ``tau_f``, ``tau_f_hat``, ... (1 kHz; ``decimate``);
  an agent's batches (``--residual-batch``) logged as their residuals, one message each;
- ``/module/<id>/band`` (derived, one per residual logged): ``t`` [s], ``upper`` = threshold and ``lower`` =
  -threshold [Nm], to plot ``e`` between them;
- ``/module/<id>/health``: ``HealthMsg``, on every change and heartbeat (4 Hz);
- ``/module/<id>/diagnosis`` (derived from the health while it has a diagnosis): ``module`` and the ``DiagnosisMsg``;
- ``/module/<id>/level`` (derived from the supervisor's view, 2 Hz): ``level``, ``level_name``, ``state``, ``role``
  (``none``, ``primary``, ``consequential``), ``present``, ``expected``, ``message``;
- ``/supervisor/health``: ``SupervisorHealth``, asked every ``health_period`` (2 Hz);
- ``/supervisor/level`` (derived from it): ``level``, ``level_name``, ``message``;
- ``/supervisor/event``: ``EventMsg``, each event as the supervisor records it;
- ``/supervisor/log`` (derived): each event as a ``foxglove.Log`` line (protobuf), for the Log panel;
- ``/sim/topology``: ``TopologyMsg`` of ``mrr sim``;
- ``/rejected``: a put on the robot's keys that was no valid message, with its key, the reason and its bytes.

Samples and residuals come at 1 kHz per module, and a Zenoh callback per message is most of what a bridge
costs: a module's ``sample`` and ``residual`` keys are subscribed on Zenoh only while a Foxglove client
subscribes to their channels (``_Watch``; ``band`` counts as the residual's), the channels advertised as the
module's first health comes. ``decimate`` keeps every N-th of each module's samples and residuals (health,
events and the supervisor are never decimated). A bad message is logged and dropped, never fatal. The
Foxglove protocol has no authentication here: anyone who reaches the port sees everything, so the server
binds to loopback unless told otherwise, with a warning.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import foxglove
import zenoh
from foxglove.channels import LogChannel
from foxglove.messages import Log, LogLevel, Timestamp

from mrr_contract import channels
from mrr_contract.client import SupervisorClient
from mrr_contract.config import default_config_path
from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.wire import DiagnosisMsg, Keys, Level, SupervisorHealth
from mrr_contract.zenoh_session import open_session

from .hosts import is_loopback, url_host
from .polling import poll_supervisor_health

__all__ = [
    "BAND_SCHEMA",
    "DIAGNOSIS_SCHEMA",
    "EVENT_TOPIC",
    "LAYOUT",
    "LEVEL_SCHEMA",
    "LOG_TOPIC",
    "SUPERVISOR_LEVEL_SCHEMA",
    "SUPERVISOR_LEVEL_TOPIC",
    "layout_topics",
    "published_topics",
    "run_foxglove",
    "topic_schema",
    "ws_url",
]

SUPERVISOR_LEVEL_TOPIC = "/supervisor/level"
EVENT_TOPIC = "/supervisor/event"
LOG_TOPIC = "/supervisor/log"
# the shipped Foxglove layout, under configs/ (default_config_path)
LAYOUT = "foxglove/mrr_layout.json"

BAND_SCHEMA: dict[str, Any] = {
    "title": "mrr.Band",
    "description": "a residual's threshold as a band around zero, for plotting e against +-threshold",
    "type": "object",
    "properties": {
        "module": {"type": "integer", "description": "the module id"},
        "t": {"type": "number", "description": "the sample's time [s]"},
        "upper": {"type": "number", "description": "the threshold [Nm]"},
        "lower": {"type": "number", "description": "minus the threshold [Nm]"},
    },
    "required": ["module", "t", "upper", "lower"],
}

_LEVEL_NAMES = [level.name for level in Level]

LEVEL_SCHEMA: dict[str, Any] = {
    "title": "mrr.ModuleLevel",
    "description": "a module's level and state as the supervisor sees them, for State Transitions panels",
    "type": "object",
    "properties": {
        "module": {"type": "integer", "description": "the module id"},
        "level": {"type": "integer", "description": "0 OK, 1 WARN, 2 ERROR, 3 STALE"},
        "level_name": {"type": "string", "enum": _LEVEL_NAMES, "description": "the level's name"},
        "state": {"type": "string", "description": "converging, monitoring, fault, removed, missing, gone, unknown"},
        "role": {
            "type": "string",
            "enum": ["none", "primary", "consequential"],
            "description": "a latched fault's role: primary, or consequential of another module's; none without one",
        },
        "consequential_of": {"type": ["integer", "null"], "description": "the module whose fault this one follows"},
        "present": {"type": "boolean", "description": "its agent's liveliness token is there"},
        "expected": {"type": "boolean", "description": "the supervisor was told to expect it"},
        "message": {"type": "string", "description": "a human-readable line"},
    },
    "required": ["module", "level", "level_name", "state", "role", "present", "expected", "message"],
}

SUPERVISOR_LEVEL_SCHEMA: dict[str, Any] = {
    "title": "mrr.SupervisorLevel",
    "description": "the robot's level (the supervisor's: STALE only if all modules are), for State Transitions panels",
    "type": "object",
    "properties": {
        "robot": {"type": "string", "description": "the robot's name"},
        "level": {"type": "integer", "description": "0 OK, 1 WARN, 2 ERROR, 3 STALE"},
        "level_name": {"type": "string", "enum": _LEVEL_NAMES, "description": "the level's name"},
        "message": {"type": "string", "description": "all OK, or each worst module's message"},
    },
    "required": ["robot", "level", "level_name", "message"],
}


def _diagnosis_schema() -> dict[str, Any]:
    schema = channels.json_schema(DiagnosisMsg)
    schema["title"] = "mrr.ModuleDiagnosis"
    schema["description"] = "a module's latched fault's diagnosis, from its agent's health"
    schema["properties"] = {"module": {"type": "integer", "description": "the module id"}, **schema["properties"]}
    schema["required"] = ["module", *schema.get("required", [])]
    return schema


DIAGNOSIS_SCHEMA: dict[str, Any] = _diagnosis_schema()

_DERIVED_SCHEMAS = {"band": BAND_SCHEMA, "diagnosis": DIAGNOSIS_SCHEMA, "level": LEVEL_SCHEMA}
# the event kinds a Log panel shows as warnings (a fault is an error unless consequential)
_WARNING_EVENTS = {"left", "missing", "stale", "consequential"}


def published_topics(modules: Iterable[int]) -> list[str]:
    """Every topic the bridge may publish for the modules ``modules`` (each appears once it has a message)."""
    per_module = ("sample", "residual", "band", "health", "diagnosis", "level")
    robot = [channels.SUPERVISOR_HEALTH_TOPIC, SUPERVISOR_LEVEL_TOPIC, EVENT_TOPIC, LOG_TOPIC]
    return [
        *(f"/module/{m}/{name}" for m in modules for name in per_module),
        *robot,
        "/sim/topology",
        channels.REJECTED_TOPIC,
    ]


def layout_topics(path: str | Path | None = None) -> set[str]:
    """The topics a Foxglove layout's panels read (default: the shipped :data:`LAYOUT`); ``/t.field`` reads ``/t``."""
    layout = json.loads(Path(path or default_config_path(LAYOUT)).read_text(encoding="utf-8"))
    topics = set()
    for config in layout["configById"].values():
        paths = [p["value"] for p in config.get("paths", [])]
        paths += [config[k] for k in ("topicPath", "topicToRender") if k in config]
        topics |= {p.split(".", 1)[0] for p in paths}
    return topics


def topic_schema(topic: str) -> dict[str, Any] | None:
    """The JSON schema of the messages the bridge logs on ``topic``; ``None`` for :data:`LOG_TOPIC` (``foxglove.Log``).

    Derived topics have their own (:data:`BAND_SCHEMA`, ...); the others are :mod:`mrr_contract.channels`'s.
    """
    if topic == LOG_TOPIC:
        return None
    if topic == SUPERVISOR_LEVEL_TOPIC:
        return SUPERVISOR_LEVEL_SCHEMA
    parts = topic.split("/")
    if len(parts) == 4 and parts[1] == "module" and parts[2].isdigit() and parts[3] in _DERIVED_SCHEMAS:
        return _DERIVED_SCHEMAS[parts[3]]
    return channels.schema_of_topic(topic)[1]


def ws_url(host: str, port: int) -> str:
    """``ws://host:port`` (an IPv6 address in brackets)."""
    return f"ws://{url_host(host)}:{port}"


def _level_name(level: int) -> str:
    return Level(level).name if 0 <= level <= 3 else str(level)


class _Bridge:
    """The channels of one Foxglove context, made on first use, and what the Zenoh puts become on them."""

    def __init__(self, keys: Keys, context: foxglove.Context, decimate: int, log_name: str) -> None:
        self.keys = keys
        self.context = context
        self.decimate = decimate
        self.log = service_logger(log_name)
        self._channels: dict[str, foxglove.Channel] = {}
        self._lock = threading.Lock()
        self._seen: dict[str, int] = {}  # puts per decimated topic
        self.logged = 0
        # there from the start: a client (a layout's panels) may subscribe before the first message comes
        self.rejected = self.channel(channels.REJECTED_TOPIC)
        self.channel(EVENT_TOPIC)
        self.events_log = LogChannel(LOG_TOPIC, context=context)

    def channel(self, topic: str) -> foxglove.Channel:
        """The channel of ``topic``, created on first use with its schema (:func:`topic_schema`)."""
        found = self._channels.get(topic)
        if found is not None:
            return found
        with self._lock:
            if topic not in self._channels:
                schema = topic_schema(topic)
                self._channels[topic] = foxglove.Channel(
                    topic, schema=schema, message_encoding=channels.MESSAGE_ENCODING, context=self.context
                )
                self.log.info("new channel %s", topic)
            return self._channels[topic]

    def emit(self, topic: str, msg: dict[str, Any], log_time: int) -> None:
        """Log ``msg`` on ``topic`` at ``log_time`` [ns since epoch]."""
        self.channel(topic).log(msg, log_time=log_time)
        self.logged += 1

    def _derived(self, topic: str, name: str) -> foxglove.Channel:
        base = topic.rsplit("/", 1)[0]
        return self.channel(f"{base}/{name}")

    def _skip(self, topic: str) -> bool:
        """Whether a 1 kHz put on ``topic`` is dropped: decimated, or nobody would see it."""
        kind = topic.rsplit("/", 1)[-1]
        if not topic.startswith("/module/") or kind not in ("sample", "residual"):
            return False
        n = self._seen.get(topic, 0)
        self._seen[topic] = n + 1
        if n % self.decimate:
            return True
        ch = self._channels.get(topic)
        if ch is None:  # its first: the channel is made and advertised
            return False
        watched = ch.has_sinks() or self.rejected.has_sinks()
        return not watched and not (kind == "residual" and self._derived(topic, "band").has_sinks())

    def on_put(self, key: str, payload: bytes, log_time: int) -> None:
        """A put on ``key`` with ``payload`` received at ``log_time`` [ns since epoch]; a batch of residuals
        (``module/<id>/residuals``) as its residuals, each logged on ``/module/<id>/residual``."""
        topic = channels.topic_of(self.keys, key)
        if topic is None:
            return
        batch = topic.endswith("/residuals")
        if not batch and self._skip(topic):
            return
        for topic, msg in channels.translate_all(self.keys, key, payload):
            if batch and topic != channels.REJECTED_TOPIC and self._skip(topic):
                continue
            self._log(topic, msg, log_time)

    def _log(self, topic: str, msg: dict[str, Any], log_time: int) -> None:
        """One message on ``topic``, and what is derived from it (a residual's band, a diagnosis, an event's line)."""
        self.emit(topic, msg, log_time)
        if topic == channels.REJECTED_TOPIC:
            return
        if topic.startswith("/module/") and topic.endswith("/residual"):
            band = {"module": msg["module"], "t": msg["t"], "upper": msg["threshold"], "lower": -msg["threshold"]}
            self._derived(topic, "band").log(band, log_time=log_time)
            self.logged += 1
        elif topic.startswith("/module/") and topic.endswith("/health") and msg.get("diagnosis") is not None:
            self._derived(topic, "diagnosis").log({"module": msg["module"], **msg["diagnosis"]}, log_time=log_time)
            self.logged += 1
        elif topic == EVENT_TOPIC:
            self._log_event(msg, log_time)

    def _log_event(self, event: dict[str, Any], log_time: int) -> None:
        """An ``EventMsg`` (as JSON) as a ``foxglove.Log`` line: a fault is an error unless consequential."""
        kind, module = event["kind"], event["module"]
        if kind == "fault":
            level = LogLevel.Warning if event.get("consequential_of") is not None else LogLevel.Error
        elif kind in _WARNING_EVENTS:
            level = LogLevel.Warning
        else:
            level = LogLevel.Info
        line = f"{kind} module {module}" + (f": {event['detail']}" if event.get("detail") else "")
        stamp = Timestamp.from_epoch_secs(event["stamp"])
        self.events_log.log(Log(timestamp=stamp, level=level, message=line, name=f"module {module}"), log_time=log_time)
        self.logged += 1

    @property
    def channel_count(self) -> int:
        """Channels made so far, the events' Log channel included."""
        return len(self._channels) + 1

    def on_health(self, view: SupervisorHealth, log_time: int) -> None:
        """The supervisor's answer, received at ``log_time`` [ns since epoch]: its health, level and module levels."""
        self.emit(channels.SUPERVISOR_HEALTH_TOPIC, channels.to_json(view), log_time)
        robot = {
            "robot": view.robot,
            "level": view.level,
            "level_name": _level_name(view.level),
            "message": view.message,
        }
        self.emit(SUPERVISOR_LEVEL_TOPIC, robot, log_time)
        for m in view.modules:
            role = "none"
            if m.consequential_of is not None:
                role = "consequential"
            elif m.fault_latched:
                role = "primary"
            level = {
                "module": m.module,
                "level": m.level,
                "level_name": _level_name(m.level),
                "state": m.state,
                "role": role,
                "consequential_of": m.consequential_of,
                "present": m.present,
                "expected": m.expected,
                "message": m.message,
            }
            self.emit(f"/module/{m.module}/level", level, log_time)


class _Watch:
    """Zenoh subscribers to a module's 1 kHz keys only while a Foxglove client subscribes to their channels.

    The bridge's cost is mostly Zenoh's callback per message (4000 a second for two modules), decoded or
    not: so ``module/<id>/sample`` is subscribed while ``/module/<id>/sample`` has a client, and
    ``module/<id>/residual`` and ``residuals`` while ``/module/<id>/residual`` or ``/module/<id>/band`` has one. The
    channels are advertised as the module's first health comes. Called on foxglove-sdk's threads.
    """

    def __init__(self, bridge: _Bridge, keys: Keys) -> None:
        self.bridge = bridge
        self.keys = keys
        self.session: zenoh.Session | None = None
        self.on_put: Any = None
        self._lock = threading.Lock()
        self._watchers: dict[str, int] = {}  # Zenoh key -> subscriptions of Foxglove clients
        self._subscribers: dict[str, Any] = {}
        self.closed = False

    @staticmethod
    def _key_of(keys: Keys, topic: str) -> str | None:
        parts = topic.split("/")
        if len(parts) != 4 or parts[1] != "module" or not parts[2].isdigit():
            return None
        if parts[3] == "sample":
            return keys.sample(parts[2])
        if parts[3] in ("residual", "band"):
            # ``residual`` and ``residuals`` (an agent's batches: --residual-batch), one subscriber for both
            return keys.residual(parts[2]) + "$*"
        return None

    def on_subscribe(self, client: Any, channel: Any) -> None:
        key = self._key_of(self.keys, channel.topic)
        if key is None:
            return
        with self._lock:
            self._watchers[key] = self._watchers.get(key, 0) + 1
        self._sync(key, channel.topic)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        key = self._key_of(self.keys, channel.topic)
        if key is None:
            return
        with self._lock:
            self._watchers[key] = max(self._watchers.get(key, 0) - 1, 0)
        self._sync(key, channel.topic)

    def _sync(self, key: str, why: str) -> None:
        """Subscribe to ``key`` while it is watched, undeclare it when it is not: the Zenoh calls outside the lock
        (an undeclare waits for a callback in flight, which may be logging into the SDK that called us)."""
        with self._lock:
            wanted = self._watchers.get(key, 0) > 0 and not self.closed and self.session is not None
            have = key in self._subscribers
            if wanted and not have:
                self._subscribers[key] = None  # being declared: a second caller does not declare it too
            old = self._subscribers.pop(key, None) if have and not wanted else None
            session, on_put = self.session, self.on_put
        if wanted and not have and session is not None:
            sub = session.declare_subscriber(key, on_put)
            with self._lock:
                self._subscribers[key] = sub
            self.bridge.log.info("subscribed to %s: a client watches %s", key, why)
            if not self._watchers.get(key, 0) or self.closed:
                self._sync(key, why)  # unwatched (or closed) while it was being declared
        elif old is not None:
            old.undeclare()
            self.bridge.log.info("unsubscribed from %s: no client watches it", key)

    def attach(self, session: zenoh.Session, on_put: Any) -> None:
        """The session to subscribe with (the server may have clients before it opens)."""
        with self._lock:
            self.session, self.on_put = session, on_put
            keys = [k for k, n in self._watchers.items() if n > 0]
        for key in keys:
            self._sync(key, "it")

    def advertise(self, module: int) -> None:
        """The module's 1 kHz channels, there to be subscribed before any of their messages comes."""
        for name in ("sample", "residual", "band"):
            self.bridge.channel(f"/module/{module}/{name}")

    @property
    def watched(self) -> list[str]:
        with self._lock:
            return sorted(k for k, s in self._subscribers.items() if s is not None)

    def close(self) -> None:
        with self._lock:
            self.closed = True
            subs = [s for s in self._subscribers.values() if s is not None]
            self._subscribers.clear()
        for sub in subs:
            sub.undeclare()


def run_foxglove(
    robot: str,
    zenoh_conf: zenoh.Config,
    host: str = "127.0.0.1",
    port: int = 8765,
    prefix: str = "mrr",
    stop: threading.Event | None = None,
    decimate: int = 1,
    health_period: float = 0.5,
    health_timeout: float = 0.4,
    name: str | None = None,
) -> int:
    """Serve the robot's keys to Foxglove on ``ws://host:port`` until ``stop`` (default: SIGINT/SIGTERM).

    Prints ``foxglove: ws://HOST:PORT`` on stdout once it listens (``port`` 0: a free port, the one printed).

    Args:
        robot: the robot's name in the keys.
        zenoh_conf: the Zenoh session's configuration.
        decimate: keep every N-th sample and residual of each module (1: all of them).
        health_period: how often the supervisor's health is asked [s].
        health_timeout: how long each ask waits for its answer [s].
        name: the server's name in Foxglove (default ``mrr <robot>``).

    Returns:
        The exit status, 0.

    Raises:
        OSError: the server cannot listen on ``host:port`` (in use, or no such address).
        RouterUnreachableError: no Zenoh router let the session in.
    """
    if decimate < 1:
        raise ValueError(f"decimate {decimate}: must be at least 1")
    log = service_logger("foxglove")
    keys = Keys(robot, prefix)
    stop = stop or stop_on_signals()
    if not is_loopback(host):
        log.warning(
            "listening on %s, not loopback: the Foxglove protocol has no authentication here, anyone who reaches "
            "the port sees every message",
            host,
        )
    context = foxglove.Context()
    bridge = _Bridge(keys, context, decimate, "foxglove")
    watch = _Watch(bridge, keys)
    try:
        # before the session: a port in use is said at once, not after waiting for a router
        server = foxglove.start_server(
            name=name or f"mrr {robot}",
            host=host,
            port=port,
            context=context,
            server_listener=watch,  # type: ignore[arg-type]  # a Protocol of foxglove's, implemented in part
        )
    except RuntimeError as exc:  # foxglove's FoxgloveError: the port in use, an address not of this machine
        raise OSError(f"cannot listen on {host}:{port}: {exc}") from None
    try:
        _serve(bridge, watch, server, keys, zenoh_conf, robot, prefix, host, stop, health_period, health_timeout)
    finally:
        server.stop()
        watch.close()
    log.info("stopped after %d messages on %d channels", bridge.logged, bridge.channel_count)
    return 0


def _serve(
    bridge: _Bridge,
    watch: _Watch,
    server: Any,
    keys: Keys,
    zenoh_conf: zenoh.Config,
    robot: str,
    prefix: str,
    host: str,
    stop: threading.Event,
    health_period: float,
    health_timeout: float,
) -> None:
    """The session's subscriptions and the supervisor's health, until ``stop``."""
    log = bridge.log
    with open_session(zenoh_conf, what="mrr foxglove") as session:

        @guarded(log, "a put")
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                bridge.on_put(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

        @guarded(log, "a health report")
        def on_health_put(sample: zenoh.Sample) -> None:
            on_sample(sample)
            module = keys.module_of(str(sample.key_expr))
            if module is not None:
                watch.advertise(module)  # a module there: its 1 kHz channels, to be subscribed

        watch.attach(session, on_sample)
        subs = [session.declare_subscriber(keys.all_health, on_health_put)]
        try:
            url = ws_url(host, server.port)
            # the low-rate keys always; a module's 1 kHz ones while a client watches them (_Watch)
            subs += [session.declare_subscriber(k, on_sample) for k in (keys.supervisor_event, keys.sim("topology"))]
            log.info("serving %s/** on %s (Foxglove: Open connection, Foxglove WebSocket)", keys.base, url)
            log.info("the layout for it: %s (Foxglove: Layouts, Import from file)", default_config_path(LAYOUT))
            print(f"foxglove: {url}", flush=True)
            supervisor = SupervisorClient(session, robot=robot, prefix=prefix, timeout=health_timeout)
            # each answer onto /supervisor/health and the levels; a silence shows as no new message
            poll_supervisor_health(
                supervisor,
                health_period,
                stop,
                lambda view: bridge.on_health(view, time.time_ns()),
                lambda _r: None,
                log,
            )
        finally:
            watch.close()
            for sub in subs:
                sub.undeclare()
