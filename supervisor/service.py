"""``mrr supervisor``: finds agents by liveliness, aggregates their health, keeps the event history.

One session: a liveliness subscriber with history (agents already there are found too),
a subscriber on every module's health, queryables for the aggregated health and the
event history, and a ticker for stale timeouts. It never computes residuals.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import msgpack

from mrr_contract.wire import HealthMsg, Keys, WireError, decode, encode
from mrr_contract.zenoh_session import open_session

from .aggregate import Aggregator, PendingEvent
from .history import EventHistory

__all__ = ["run_supervisor"]


def run_supervisor(
    robot: str,
    zenoh_conf: Any,
    expected: Iterable[int] = (),
    events_file: str | Path | None = None,
    prefix: str = "mrr",
    stale_timeout: float = 1.0,
    tick: float = 0.1,
    stop: threading.Event | None = None,
) -> int:
    """Serve until ``stop`` (default: SIGINT/SIGTERM) is set; returns the exit status."""
    import zenoh  # noqa: PLC0415

    keys = Keys(robot, prefix)
    agg = Aggregator(robot=robot, expected=list(expected), stale_timeout=stale_timeout)
    history = EventHistory(events_file)
    lock = threading.Lock()
    counters = {"bad_health": 0}
    if stop is None:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda _s, _f: stop.set())

    event_pub: list[Any] = []

    def record(events: list[PendingEvent]) -> None:
        for ev in events:
            if ev.kind == "fault" and history.has_fault(ev.module, ev.detection_time):
                # a latched fault the agent reports again after a supervisor restart or a reconnection:
                # already on record with its original detection time
                continue
            msg = history.record(ev, time.time())
            if event_pub:
                # the live event stream, for dashboards: each event once it is durable
                event_pub[0].put(encode(msg))
            print(f"mrr supervisor: {msg.kind} module {msg.module} {msg.detail}".rstrip(), file=sys.stderr, flush=True)

    def on_token(sample: Any) -> None:
        mid = keys.module_of(str(sample.key_expr))
        if mid is None:
            return
        with lock:
            now = time.monotonic()
            record(agg.joined(mid, now) if sample.kind == zenoh.SampleKind.PUT else agg.left(mid, now))

    def on_health(sample: Any) -> None:
        try:
            msg = decode(HealthMsg, sample.payload.to_bytes())
        except WireError:
            msg = None
        if msg is None or keys.module_of(str(sample.key_expr)) != msg.module:
            with lock:
                counters["bad_health"] += 1
            return
        with lock:
            record(agg.health(msg, time.monotonic()))

    removed: set[int] = set()

    def on_topology(sample: Any) -> None:
        # the simulated bus (or a robot's driver) says which modules were unplugged on purpose
        try:
            body = msgpack.unpackb(sample.payload.to_bytes())
            gone = {int(m) for m in body.get("unplugged", [])}
            back = {int(m) for m in body.get("modules", [])}
        except Exception:
            with lock:
                counters["bad_topology"] = counters.get("bad_topology", 0) + 1
            return
        with lock:
            for mid in sorted(gone - removed):
                record(agg.removed(mid))
            removed.difference_update(back)
            removed.update(gone)
            for mid in back:
                if mid in agg.modules:
                    agg.modules[mid].removed = False

    def on_health_query(query: Any) -> None:
        with lock:
            snap = agg.snapshot(time.monotonic(), time.time())
            if history.write_errors:
                snap = snap.model_copy(
                    update={"message": snap.message + f"; {history.write_errors} event(s) not written to disk"}
                )
        query.reply(keys.supervisor_health, encode(snap))

    def on_events_query(query: Any) -> None:
        with lock:
            events = [e.model_dump() for e in history.events]
        query.reply(keys.supervisor_events, json.dumps(events).encode())

    with open_session(zenoh_conf, what="mrr supervisor") as session:
        event_pub.append(session.declare_publisher(keys.supervisor_event))
        token = session.liveliness().declare_token(keys.supervisor)
        health_sub = session.declare_subscriber(keys.all_health, on_health)
        live_sub = session.liveliness().declare_subscriber(keys.all_agents, on_token, history=True)
        topo_sub = session.declare_subscriber(keys.sim("topology"), on_topology)
        q_health = session.declare_queryable(keys.supervisor_health, on_health_query)
        q_events = session.declare_queryable(keys.supervisor_events, on_events_query)
        print(f"mrr supervisor: watching {keys.all_agents}", file=sys.stderr, flush=True)
        # expected modules still without an agent once the liveliness history is in: recorded as missing
        check_missing_at: float | None = time.monotonic() + 2.0 * stale_timeout
        while not stop.wait(tick):
            with lock:
                now = time.monotonic()
                record(agg.tick(now))
                if check_missing_at is not None and now >= check_missing_at:
                    check_missing_at = None
                    missing = [mid for mid, m in sorted(agg.modules.items()) if m.expected and not m.present]
                    record([PendingEvent("missing", mid, "expected module has no agent") for mid in missing])
        for entity in (q_events, q_health, topo_sub, live_sub, health_sub, token):
            entity.undeclare()
    history.close()
    return 0
