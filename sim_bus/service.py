"""``mrr sim``: the simulated robot in real time on Zenoh, publishing each module's samples as its hardware would.

Queries reconfigure it while it runs (payloads and replies are msgpack maps):

    <prefix>/<robot>/sim/inject   {module, kind, at? | in?, for?, rate?, level?}  -> {ok, fault}
    <prefix>/<robot>/sim/plug     {}                                        -> {ok, module, modules}
    <prefix>/<robot>/sim/unplug   {module}                                  -> {ok, modules}
    <prefix>/<robot>/sim/state    {}                                        -> {t, modules, faults}

and ``<prefix>/<robot>/sim/topology`` carries ``{modules, unplugged}`` on every change, so
the supervisor knows a module removed on purpose from a lost one.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Any

import msgpack

from mrr_contract.config import RobotConfig
from mrr_contract.errors import PlantDivergedError
from mrr_contract.scenario import FaultConfig, ScenarioConfig
from mrr_contract.wire import Keys, SampleMsg, encode
from mrr_contract.zenoh_session import open_session

from .live import LiveRobot

__all__ = ["run_sim", "sim_keys"]


def sim_keys(keys: Keys) -> dict[str, str]:
    """The simulator's own keys under the robot's base."""
    return {name: keys.sim(name) for name in ("inject", "plug", "unplug", "state", "topology")}


def run_sim(
    inventory: RobotConfig,
    initial: int,
    scenario: ScenarioConfig,
    zenoh_conf: Any,
    prefix: str = "mrr",
    duration: float | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Run in real time until ``duration`` (sim seconds) or ``stop`` (default: SIGINT/SIGTERM).

    Returns 0, or 1 if the plant diverged (it then stops publishing).
    """
    import zenoh  # noqa: PLC0415

    keys = Keys(inventory.name, prefix)
    sk = sim_keys(keys)
    live = LiveRobot(inventory, initial, scenario)
    lock = threading.Lock()
    if stop is None:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda _s, _f: stop.set())
    unplugged: list[int] = []

    def reply(query: Any, key: str, body: dict[str, Any]) -> None:
        query.reply(key, msgpack.packb(body))

    def payload_of(query: Any) -> dict[str, Any]:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        data = msgpack.unpackb(raw) if raw else {}
        if not isinstance(data, dict):
            raise ValueError("the query payload must be a msgpack map")
        return data

    with open_session(zenoh_conf, what="mrr sim") as session:
        pubs: dict[int, Any] = {}
        topology = session.declare_publisher(sk["topology"])

        def publish_topology() -> None:
            topology.put(msgpack.packb({"modules": live.module_ids, "unplugged": unplugged}))

        def sync_publishers() -> None:
            for mid in live.module_ids:
                if mid not in pubs:
                    pubs[mid] = session.declare_publisher(
                        keys.sample(mid), congestion_control=zenoh.CongestionControl.BLOCK
                    )
            for mid in [m for m in pubs if m not in live.module_ids]:
                pubs.pop(mid).undeclare()
            publish_topology()

        def on_inject(query: Any) -> None:
            try:
                d = payload_of(query)
                with lock:
                    # "at": absolute simulated time; "in": seconds from now
                    onset = float(d["at"]) if "at" in d else live.t + float(d.get("in", 0.0))
                    end = onset + float(d["for"]) if d.get("for") else None
                    fault = FaultConfig(
                        module=int(d["module"]),
                        kind=d["kind"],
                        onset=onset,
                        end=end,
                        rate=float(d.get("rate", 1.0)),
                        level=d.get("level"),
                    )
                    live.inject(fault)
                print(
                    f"mrr sim: injected {fault.kind} on module {fault.module} at t={onset:.3f} s",
                    file=sys.stderr,
                    flush=True,
                )
                reply(query, sk["inject"], {"ok": True, "fault": fault.model_dump()})
            except Exception as exc:  # a bad query never stops the bus
                reply(query, sk["inject"], {"ok": False, "error": str(exc)})

        def on_plug(query: Any) -> None:
            try:
                with lock:
                    mid = live.plug()
                    if mid in unplugged:
                        unplugged.remove(mid)
                    sync_publishers()
                    modules = live.module_ids
                print(f"mrr sim: plugged module {mid} at t={live.t:.3f} s", file=sys.stderr, flush=True)
                reply(query, sk["plug"], {"ok": True, "module": mid, "modules": modules})
            except Exception as exc:  # a bad query never stops the bus
                reply(query, sk["plug"], {"ok": False, "error": str(exc)})

        def on_unplug(query: Any) -> None:
            try:
                d = payload_of(query)
                with lock:
                    mid = int(d["module"])
                    live.unplug(mid)
                    unplugged.append(mid)
                    sync_publishers()
                    modules = live.module_ids
                print(f"mrr sim: unplugged module {mid} at t={live.t:.3f} s", file=sys.stderr, flush=True)
                reply(query, sk["unplug"], {"ok": True, "modules": modules})
            except Exception as exc:  # a bad query never stops the bus
                reply(query, sk["unplug"], {"ok": False, "error": str(exc)})

        def on_state(query: Any) -> None:
            with lock:
                body = {"t": live.t, "modules": live.module_ids, "faults": [f.model_dump() for f in live._faults]}
            reply(query, sk["state"], body)

        queryables = [
            session.declare_queryable(sk["inject"], on_inject),
            session.declare_queryable(sk["plug"], on_plug),
            session.declare_queryable(sk["unplug"], on_unplug),
            session.declare_queryable(sk["state"], on_state),
        ]
        with lock:
            sync_publishers()
        print(
            f"mrr sim: {inventory.name} with modules {live.module_ids} at {scenario.rate:g} Hz",
            file=sys.stderr,
            flush=True,
        )
        start = time.monotonic()
        next_topology = start + 1.0
        status = 0
        while not stop.is_set() and (duration is None or live.t < duration):
            if time.monotonic() >= next_topology:
                # republished every second, so a supervisor that (re)starts later learns it too
                next_topology += 1.0
                with lock:
                    publish_topology()
            with lock:
                try:
                    samples = live.step()
                except PlantDivergedError as exc:
                    # nothing true is left to publish: stop, and the agents' STALE shows it
                    print(f"mrr sim: error: {exc}", file=sys.stderr, flush=True)
                    status = 1
                    break
                for s in samples:
                    msg = SampleMsg(t=s.t, seq=s.seq, q=s.q, qd=s.qd, tau_cmd=s.tau_cmd, tau_s=s.tau_s)
                    pubs[s.module].put(encode(msg))
            # real time: the next sample is due at start + k dt
            delay = start + live.t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        for q in queryables:
            q.undeclare()
        for p in pubs.values():
            p.undeclare()
    return status
