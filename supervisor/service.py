"""``mrr supervisor``: Zenoh wired to the :class:`~supervisor.core.Supervisor`, and nothing else.

One session: a liveliness subscriber with history (agents already there are found too), a
subscriber on every module's health and on the topology, queryables for the aggregated health
and the event history, a publisher of each event as it is recorded, and a ticker for the
timeouts. Every callback takes the lock and hands the message and the clock to the core; the
history's writer thread puts what the core recorded on disk (one fsync a batch, off the lock) and
then publishes it. It never computes residuals.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable
from pathlib import Path

import zenoh

from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.wire import EventMsg, Keys, encode
from mrr_contract.zenoh_session import msgpack_encoding, open_session, reply_error

from .core import Supervisor
from .history import EventHistory, HistoryWriter

__all__ = ["run_supervisor"]


def run_supervisor(
    robot: str,
    zenoh_conf: zenoh.Config,
    expected: Iterable[int] = (),
    events_file: str | Path | None = None,
    prefix: str = "mrr",
    stale_timeout: float = 1.0,
    tick: float = 0.1,
    stop: threading.Event | None = None,
) -> int:
    """Serve until ``stop`` (default: SIGINT/SIGTERM) is set; returns the exit status."""
    log = service_logger("supervisor")
    keys = Keys(robot, prefix)
    history = EventHistory(events_file, group_commit=True)
    core = Supervisor(keys, history, expected=expected, stale_timeout=stale_timeout)
    lock = threading.Lock()
    stop = stop or stop_on_signals()
    msgpack = msgpack_encoding()

    with open_session(zenoh_conf, what="mrr supervisor") as session:
        event_pub = session.declare_publisher(keys.supervisor_event, encoding=msgpack)

        def publish(events: list[EventMsg]) -> None:
            for msg in events:
                # the live event stream, for dashboards: each event once it is durable
                event_pub.put(encode(msg))
                log.info("%s module %d%s", msg.kind, msg.module, f": {msg.detail}" if msg.detail else "")

        writer = HistoryWriter(history, publish).start()

        @guarded(log, "a liveliness token")
        def on_token(sample: zenoh.Sample) -> None:
            with lock:
                present = sample.kind == zenoh.SampleKind.PUT
                core.on_token(str(sample.key_expr), present, time.monotonic(), time.time())

        @guarded(log, "a health report")
        def on_health(sample: zenoh.Sample) -> None:
            with lock:
                core.on_health(str(sample.key_expr), sample.payload.to_bytes(), time.monotonic(), time.time())

        @guarded(log, "a topology message")
        def on_topology(sample: zenoh.Sample) -> None:
            with lock:
                core.on_topology(sample.payload.to_bytes(), time.time())

        @guarded(log, "a health query", on_error=reply_error)
        def on_health_query(query: zenoh.Query) -> None:
            with lock:
                reply = core.health(time.monotonic(), time.time())
            query.reply(keys.supervisor_health, encode(reply), encoding=msgpack)

        @guarded(log, "an events query", on_error=reply_error)
        def on_events_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else None
            with lock:
                reply = core.events(payload)
            query.reply(keys.supervisor_events, encode(reply), encoding=msgpack)

        token = session.liveliness().declare_token(keys.supervisor)
        health_sub = session.declare_subscriber(keys.all_health, on_health)
        live_sub = session.liveliness().declare_subscriber(keys.all_agents, on_token, history=True)
        with lock:
            core.watching(time.monotonic())  # the tokens there already come in now: the missing check waits
        topo_sub = session.declare_subscriber(keys.sim("topology"), on_topology)
        q_health = session.declare_queryable(keys.supervisor_health, on_health_query)
        q_events = session.declare_queryable(keys.supervisor_events, on_events_query)
        log.info("watching %s", keys.all_agents)
        while not stop.wait(tick):
            with lock:
                core.tick(time.monotonic(), time.time())
        q_events.undeclare()
        q_health.undeclare()
        topo_sub.undeclare()
        live_sub.undeclare()
        health_sub.undeclare()
        token.undeclare()
        writer.stop()  # what is queued goes to disk and out before the session closes
    history.close()
    return 0
