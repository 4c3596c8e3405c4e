"""``mrr sim``: the simulated robot in real time on Zenoh, publishing each module's samples as its hardware would.

Queries reconfigure it while it runs (the requests and replies of :mod:`mrr_contract.wire`):

    <prefix>/<robot>/sim/inject   InjectRequest  -> InjectReply
    <prefix>/<robot>/sim/plug     PlugRequest    -> PlugReply
    <prefix>/<robot>/sim/unplug   UnplugRequest  -> UnplugReply
    <prefix>/<robot>/sim/state    StateRequest   -> SimState

and ``<prefix>/<robot>/sim/topology`` carries a TopologyMsg on every change and every second,
so the supervisor knows a module removed on purpose from a lost one. A refused request gets
``ok: false`` and the reason; the bus goes on.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Literal

import zenoh

from mrr_contract.config import RobotConfig
from mrr_contract.errors import MrrError, PlantDivergedError
from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.scenario import FaultConfig, ScenarioConfig
from mrr_contract.wire import (
    InjectReply,
    InjectRequest,
    Keys,
    PlugReply,
    PlugRequest,
    SampleMsg,
    SimReply,
    SimState,
    StateRequest,
    TopologyMsg,
    UnplugReply,
    UnplugRequest,
    WireError,
    decode_request,
    encode,
)
from mrr_contract.zenoh_session import msgpack_encoding, open_session, reply_error

from .live import LiveRobot
from .ros2_arm import Ros2Arm

__all__ = ["run_sim"]


def run_sim(
    inventory: RobotConfig,
    initial: int,
    scenario: ScenarioConfig,
    zenoh_conf: zenoh.Config,
    prefix: str = "mrr",
    duration: float | None = None,
    stop: threading.Event | None = None,
    ros2: bool = False,
) -> int:
    """Run in real time until ``duration`` (sim seconds) or ``stop`` (default: SIGINT/SIGTERM).

    ``ros2``: publish as a ROS 2 arm does (:class:`~sim_bus.ros2_arm.Ros2Arm`: ``JointState`` and commands on
    rmw_zenoh's keys, as the robot file's ``ros2:`` block maps the joints) instead of each module's ``SampleMsg``.

    Returns 0, or 1 if the plant diverged (it then stops publishing).
    """
    log = service_logger("sim")
    keys = Keys(inventory.name, prefix)
    live = LiveRobot(inventory, initial, scenario)
    lock = threading.Lock()
    stop = stop or stop_on_signals()
    unplugged: list[int] = []
    msgpack = msgpack_encoding()
    if ros2 and inventory.ros2 is None:
        raise ValueError(f"{inventory.source}: --ros2 needs the robot file's ros2: block")

    def reply(query: zenoh.Query, key: str, body: SimReply | SimState) -> None:
        query.reply(key, encode(body), encoding=msgpack)

    def payload_of(query: zenoh.Query) -> bytes | None:
        return query.payload.to_bytes() if query.payload is not None else None

    def refusing(
        name: Literal["inject", "plug", "unplug"], cls: type[SimReply]
    ) -> Callable[[zenoh.Query, Exception], None]:
        """What answers a request that failed unexpectedly: ``ok: false`` and the reason, never silence."""
        return lambda query, exc: reply(query, keys.sim(name), cls(ok=False, error=f"{type(exc).__name__}: {exc}"))

    with open_session(zenoh_conf, what="mrr sim") as session:
        pubs: dict[int, zenoh.Publisher] = {}
        topology = session.declare_publisher(keys.sim("topology"), encoding=msgpack)

        def publish_topology() -> None:
            topology.put(encode(TopologyMsg(modules=live.module_ids, unplugged=unplugged)))

        arm: Ros2Arm | None = None
        ros2_pubs: dict[str, zenoh.Publisher] = {}
        graph: list[zenoh.LivelinessToken] = []
        if ros2 and inventory.ros2 is not None:
            gears = {m.id: m.gear_ratio for m in inventory.modules if m.id in inventory.ros2.joints}
            arm = Ros2Arm(inventory.ros2, gears, str(session.info.zid()))
            ros2_pubs = {
                key: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                for key in (arm.state.key, arm.command.key)
            }
            # a node of the robot's ROS 2 graph while it publishes (ros2 node list, ros2 topic info -v)
            graph = [session.liveliness().declare_token(token) for token in arm.tokens]

        def sync_publishers() -> None:
            for mid in live.module_ids if arm is None else ():
                if mid not in pubs:
                    pubs[mid] = session.declare_publisher(
                        keys.sample(mid), encoding=msgpack, congestion_control=zenoh.CongestionControl.BLOCK
                    )
            for mid in [m for m in pubs if m not in live.module_ids]:
                pubs.pop(mid).undeclare()
            publish_topology()

        @guarded(log, "an inject query", on_error=refusing("inject", InjectReply))
        def on_inject(query: zenoh.Query) -> None:
            key = keys.sim("inject")
            try:
                req = decode_request(InjectRequest, payload_of(query))
                with lock:
                    # "at": absolute simulated time; "in": seconds from now
                    onset = req.at if req.at is not None else live.t + (req.in_ or 0.0)
                    fault = FaultConfig(
                        module=req.module,
                        kind=req.kind,
                        onset=onset,
                        end=onset + req.for_ if req.for_ is not None else None,
                        rate=req.rate,
                        level=req.level,
                        size=req.size,
                        gain=req.gain,
                    )
                    live.inject(fault)
            except (WireError, MrrError, ValueError) as exc:  # a bad request never stops the bus
                reply(query, key, InjectReply(ok=False, error=str(exc)))
                return
            log.info("injected %s on module %d at t=%.3f s", fault.kind, fault.module, onset)
            reply(query, key, InjectReply(fault=fault))

        @guarded(log, "a plug query", on_error=refusing("plug", PlugReply))
        def on_plug(query: zenoh.Query) -> None:
            key = keys.sim("plug")
            try:
                decode_request(PlugRequest, payload_of(query))
                with lock:
                    mid = live.plug()
                    if mid in unplugged:
                        unplugged.remove(mid)
                    sync_publishers()
                    modules, t = live.module_ids, live.t
            except (WireError, MrrError) as exc:
                reply(query, key, PlugReply(ok=False, error=str(exc)))
                return
            log.info("plugged module %d at t=%.3f s", mid, t)
            reply(query, key, PlugReply(module=mid, modules=modules))

        @guarded(log, "an unplug query", on_error=refusing("unplug", UnplugReply))
        def on_unplug(query: zenoh.Query) -> None:
            key = keys.sim("unplug")
            try:
                req = decode_request(UnplugRequest, payload_of(query))
                with lock:
                    live.unplug(req.module)
                    unplugged.append(req.module)
                    sync_publishers()
                    modules, t = live.module_ids, live.t
            except (WireError, MrrError) as exc:
                reply(query, key, UnplugReply(ok=False, error=str(exc)))
                return
            log.info("unplugged module %d at t=%.3f s", req.module, t)
            reply(query, key, UnplugReply(modules=modules))

        @guarded(log, "a state query", on_error=reply_error)
        def on_state(query: zenoh.Query) -> None:
            decode_request(StateRequest, payload_of(query))  # a bad request gets the error reply
            with lock:
                state = SimState(t=live.t, modules=live.module_ids, faults=live.scheduled_faults)
            reply(query, keys.sim("state"), state)

        queryables = [
            session.declare_queryable(keys.sim("inject"), on_inject),
            session.declare_queryable(keys.sim("plug"), on_plug),
            session.declare_queryable(keys.sim("unplug"), on_unplug),
            session.declare_queryable(keys.sim("state"), on_state),
        ]
        with lock:
            sync_publishers()
        log.info("%s with modules %s at %g Hz", inventory.name, live.module_ids, scenario.rate)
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
                    log.error("%s", exc)
                    status = 1
                    break
                if arm is not None and samples:
                    # one JointState of every joint, then the controller's commands (a ROS 2 arm's two topics)
                    by_module = {s.module: (s.q, s.qd, s.tau_cmd, s.tau_s) for s in samples}
                    for put in arm.messages(samples[0].t, by_module, time.time_ns()):
                        ros2_pubs[put.key].put(put.payload, attachment=put.attachment)
                for s in samples if arm is None else ():
                    msg = SampleMsg(t=s.t, seq=s.seq, q=s.q, qd=s.qd, tau_cmd=s.tau_cmd, tau_s=s.tau_s)
                    # stamped, so an agent can tell how far behind its samples it runs (its health's lag)
                    pubs[s.module].put(encode(msg), timestamp=session.new_timestamp())
            # real time: the next sample is due at start + k dt
            delay = start + live.t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        for q in queryables:
            q.undeclare()
        for p in [*pubs.values(), *ros2_pubs.values()]:
            p.undeclare()
        for token in graph:
            token.undeclare()
    return status
