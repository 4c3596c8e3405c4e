"""``mrr demo``: every service as its own process on loopback, the paper's scenario, a hot-plug along the way.

Starts an embedded router on a free port, the supervisor, one agent per module and the
simulated bus; plugs a third module (and starts its agent), unplugs it again; injects the
paper's fault; serves the dashboard (``mrr dashboard``, as the operator) and the Foxglove bridge
(``mrr foxglove``) and prints their addresses;
shows the supervisor's view once a second (one live table in a terminal, a line a second
otherwise); prints the events; and stops everything, on its own or on Ctrl-C. ``--json`` prints
the final status and the events (the addresses go to stderr).

The fault comes with a jolt on the other joint (unless ``--no-jolt``): 0.2 Nm for 30 ms,
0.15 s after the onset, once the faulty module has flagged. It stands in for a neighbour's
jolt, which this arm's joint torque sensors keep from reaching the other module's residual (a
free swing of joint 1 leaves module 2's |e| below 13 % of its threshold), so that the view
shows the supervisor marking a flag that follows another module's as consequential.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from mrr_contract.wire import PlugReply

from .live_table import LiveView
from .processes import ProcessGroup, free_port, port_free, wait_for_port
from .queries import describe_sim_reply

__all__ = ["ROUTER_PORT", "router_port", "run_demo"]

ROBOT = "robots/paper_two_link_plus.yaml"
# the stand-in for a neighbour's jolt: a bias on the other joint [s after the onset, s, Nm]
JOLT_AFTER, JOLT_FOR, JOLT_SIZE = 0.15, 0.03, 0.2


# Zenoh's default port: where every mrr client (mrr status, events, record, inject, ros2-diagnostics) and
# rmw_zenoh's sessions look for a router when told nothing
ROUTER_PORT = 7447


def router_port(asked: int | None) -> tuple[int, bool]:
    """The demo router's port and whether it is Zenoh's default: ``asked`` (0: any free one), else 7447 when free,
    else a free one.

    Raises:
        RuntimeError: the port asked for is taken.
    """
    if asked is None:
        return (ROUTER_PORT, True) if port_free(ROUTER_PORT) else (free_port(), False)
    if asked == 0:
        port = free_port()
    elif not port_free(asked):
        raise RuntimeError(f"--router-port {asked}: something listens on 127.0.0.1:{asked} already")
    else:
        port = asked
    return port, port == ROUTER_PORT


def _reach_hint(endpoint: str, default: bool, secure: bool) -> str:
    """How another terminal's commands reach the demo's router, to print beside its address."""
    login = " with a client file (--config configs/zenoh/operator.json5)" if secure else ""
    if default:
        return f"Zenoh's default port: other mrr commands (mrr status, mrr events, ...) reach it as written{login}"
    return (
        f"not Zenoh's default port {ROUTER_PORT}: give other mrr commands -e {endpoint} (mrr status -e {endpoint}), "
        f"or export MRR_CONNECT={endpoint}" + (f"; and each{login}" if secure else "")
    )


# how long an unplug waits for the plugged module's agent to join [s]
PLUG_JOIN_WAIT = 20.0
# how long, after the run, the demo waits for the fault's diagnosis and every alarm's role to arrive [s]: on a
# loaded machine a hosted agent's diagnosis, or a neighbour's flag before the faulty module's, comes seconds late
SETTLE_WAIT = 20.0


def _attributed(status: Any, faulty: int) -> bool:
    """Whether ``faulty``'s fault is latched and primary, and every other latched fault consequential of it."""
    if status is None:
        return False
    return any(v.module == faulty and v.fault_latched and v.consequential_of is None for v in status.modules) and all(
        v.consequential_of == faulty for v in status.modules if v.module != faulty and v.fault_latched
    )


def _settled(status: Any, faulty: int) -> bool:
    """Whether the view is final: the fault attributed (:func:`_attributed`) and its diagnosis in."""
    return _attributed(status, faulty) and any(v.module == faulty and v.diagnosis is not None for v in status.modules)


def _wait_present(supervisor: Any, module: int, deadline: float) -> bool:
    """Whether the supervisor sees ``module``'s agent present before ``deadline`` (monotonic) [s]."""
    from mrr_contract.client import NoAnswerError

    while True:
        with contextlib.suppress(NoAnswerError):
            if any(m.module == module and m.present for m in supervisor.health().modules):
                return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)


def _stop_services(procs: ProcessGroup) -> None:
    """The bus first, then the viewers, the agents, the supervisor (it records them leaving), the router last."""

    def rank(name: str) -> int:
        return {"sim": 0, "dashboard": 1, "foxglove": 1, "supervisor": 3, "router": 4}.get(name, 2)

    old = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        procs.stop_all(rank)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def run_demo(args: argparse.Namespace) -> int:
    """Run the demo; returns the exit status (0 when the fault was detected on the right module)."""
    import zenoh

    from mrr_contract.client import NoAnswerError, RequestRefusedError, SimClient, SupervisorClient
    from mrr_contract.config import default_config_path, load_robot_config
    from mrr_contract.wire import EventMsg, SupervisorHealth
    from mrr_contract.zenoh_session import client_config

    robot_file = str(default_config_path(ROBOT))
    robot_name = load_robot_config(robot_file).name  # the name the keys use
    detector_file = str(default_config_path("detectors/paper_two_link_plus.yaml"))
    try:
        port, default_port = router_port(args.router_port)
    except RuntimeError as exc:
        print(f"mrr demo: error: {exc}", file=sys.stderr)
        return 2
    endpoint = f"tcp/127.0.0.1:{port}"
    logdir = Path(args.logs) if args.logs else Path(tempfile.mkdtemp(prefix="mrr-demo-"))
    logdir.mkdir(parents=True, exist_ok=True)
    procs = ProcessGroup(logdir)
    view = LiveView(live=sys.stdout.isatty() and not args.json and not args.no_live)

    def say(message: str) -> None:
        if not args.json:
            view.line(message)

    def tell(message: str) -> None:
        """What the user needs to act on (an address): on stdout, or stderr under --json."""
        view.line(message, stream=sys.stderr if args.json else sys.stdout)

    common = ["--robot", robot_file, "--connect", endpoint]

    def secured(user: str) -> list[str]:
        """``--config`` of ``user``'s client file under --secure (configs/zenoh: demo passwords, the ACL)."""
        return ["--config", str(default_config_path(f"zenoh/{user}.json5"))] if args.secure else []

    def start_agent(m: int) -> None:
        """Module ``m``'s agent, a process of its own (as its own user under --secure)."""
        procs.mrr(f"agent{m}", "agent", "--module", str(m), "--detector", detector_file, *common, *secured(f"agent{m}"))

    # the demo's own session is an operator's: it reads the supervisor and reconfigures the bus
    conf = client_config(endpoint, default_config_path("zenoh/operator.json5") if args.secure else None)
    status: SupervisorHealth | None = None
    events: list[EventMsg] = []
    interrupted = False
    session: zenoh.Session | None = None

    def interrupt(_sig: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    # explicit for SIGINT too: a demo started in the background of a script inherits it ignored
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, interrupt)
    if args.fault_at >= args.duration:
        print(
            f"mrr demo: warning: --duration {args.duration:g} s ends before the fault's onset (--fault-at "
            f"{args.fault_at:g} s): no fault is injected, and there is nothing to detect",
            file=sys.stderr,
            flush=True,
        )
    try:
        taken = "" if default_port or args.router_port is not None else f" ({ROUTER_PORT} is taken: another router?)"
        tell(
            f"mrr demo: router on {endpoint}{taken}"
            + (" (secured: configs/zenoh, one user per service)" if args.secure else "")
            + f"; logs in {logdir}"
        )
        tell(f"mrr demo: {_reach_hint(endpoint, default_port, args.secure)}")
        procs.mrr("router", "router", "--listen", endpoint, *secured("router"))
        try:
            wait_for_port(port, 15.0)
        except TimeoutError as exc:
            raise RuntimeError(f"the router did not start: {exc}") from None
        events_file = logdir / "events.jsonl"
        if events_file.exists():
            # a demo starts a fresh history; the last run's is kept beside it
            events_file.replace(logdir / "events.previous.jsonl")
        procs.mrr(
            "supervisor",
            "supervisor",
            *common,
            "--expect",
            "1,2",
            "--events-file",
            str(events_file),
            *secured("supervisor"),
        )
        if args.host_agents:
            # modules 1 and 2 in one process (the hot-plugged module 3 still gets its own)
            # (under --secure as the host user: every agent's rights on one session, configs/zenoh/host.json5)
            procs.mrr("agents", "agent", "--module", "1,2", "--detector", detector_file, *common, *secured("host"))
        else:
            for m in (1, 2):
                start_agent(m)
        if not args.no_dashboard:
            dport = args.dashboard_port or free_port()
            procs.mrr(
                "dashboard",
                "dashboard",
                *common,
                "--port",
                str(dport),
                "--role",
                "operator",
                *secured("operator"),
            )
            try:
                wait_for_port(dport, 20.0)
            except TimeoutError:
                raise RuntimeError(f"the dashboard did not start; see {logdir / 'dashboard.log'}") from None
            tell(f"mrr demo: dashboard on http://127.0.0.1:{dport}/ (operator: reset, inject, plug, unplug)")
        if not args.no_foxglove:
            fport = free_port()
            # the bridge only reads: the dashboard user's rights under --secure
            procs.mrr("foxglove", "foxglove", *common, "--port", str(fport), *secured("dashboard"))
            try:
                wait_for_port(fport, 20.0)
            except TimeoutError:
                raise RuntimeError(f"the Foxglove bridge did not start; see {logdir / 'foxglove.log'}") from None
            tell(
                f"mrr demo: Foxglove on ws://127.0.0.1:{fport} (Open connection > Foxglove WebSocket; layout "
                "configs/foxglove/mrr_layout.json)"
            )
        session = zenoh.open(conf)
        sim = SimClient(session, robot=robot_name)
        supervisor = SupervisorClient(session, robot=robot_name, timeout=2.0)
        time.sleep(1.5)
        procs.mrr("sim", "sim", *common, "--modules", "2", "--duration", str(args.duration + 5), *secured("bus"))

        def sim_request(what: str, ask: Callable[[], BaseModel], unplugged: int | None = None) -> BaseModel | None:
            """A request to the bus; its answer (or refusal) shown, ``None`` if refused or unanswered."""
            try:
                reply = ask()
            except RequestRefusedError as exc:
                say(f"{what}: refused: {exc}")
                return None
            except NoAnswerError as exc:
                say(f"{what}: {exc}")
                return None
            say(f"{what}: {describe_sim_reply(reply, unplugged)}")
            return reply

        # the bus answers once it runs
        ready_by = time.monotonic() + 20.0
        while True:
            try:
                t = sim.state().t
                break
            except NoAnswerError:
                if time.monotonic() > ready_by:
                    raise RuntimeError(f"the simulator did not start; see {logdir / 'sim.log'}") from None
                time.sleep(0.2)
        # the fault is scheduled at once, at its simulated time; plug and unplug as the time comes
        if args.fault_at < args.duration:
            # the paper's saturation level; a bias of 0.1 Nm (what the ramp reaches after 0.1 s)
            level, size = (0.15 if args.fault == "saturation" else None), 0.1
            sim_request(
                "inject", lambda: sim.inject(args.fault_joint, args.fault, at=args.fault_at, level=level, size=size)
            )
            if not args.no_jolt:
                other = 3 - args.fault_joint
                say(
                    f"a {1000 * JOLT_FOR:.0f} ms jolt on joint {other}, {JOLT_AFTER:g} s after the fault: a stand-in "
                    f"for a neighbour's (this arm's torque sensors keep module {other} from seeing joint "
                    f"{args.fault_joint}'s fault)"
                )
                at = args.fault_at + JOLT_AFTER
                sim_request("inject", lambda: sim.inject(other, "bias", at=at, for_=JOLT_FOR, size=JOLT_SIZE))
        plan = sorted(p for p in [(args.plug_at, "plug"), (args.unplug_at, "unplug")] if 0.0 <= p[0] < args.duration)
        wall0 = time.monotonic()
        while time.monotonic() - wall0 < args.duration + 60:
            with contextlib.suppress(NoAnswerError):  # a slow answer: the last time stands, the view still updates
                t = sim.state().t
            while plan and t >= plan[0][0]:
                _, what = plan.pop(0)
                if what == "plug":
                    plugged = sim_request(f"t={t:6.2f} s  plug", sim.plug)
                    if isinstance(plugged, PlugReply) and plugged.module is not None:
                        start_agent(plugged.module)
                else:
                    # a loaded machine starts an agent in seconds: module 3 is unplugged once its agent has
                    # joined, so that the demo shows it joining and leaving (and its agent's token never comes
                    # after the unplug)
                    if not _wait_present(supervisor, 3, time.monotonic() + PLUG_JOIN_WAIT):
                        say(f"t={t:6.2f} s  module 3's agent did not join within {PLUG_JOIN_WAIT:g} s")
                    if sim_request(f"t={t:6.2f} s  unplug", lambda: sim.unplug(3), unplugged=3) is not None:
                        procs.stop("agent3")
            try:
                status = supervisor.health()
            except NoAnswerError:
                status = None
            if status is not None and not args.json:
                view.show(t, status)
            if t >= args.duration:
                break
            dead = procs.exited()
            if dead:
                raise RuntimeError(f"service(s) {', '.join(dead)} stopped on their own; see their logs in {logdir}")
            time.sleep(1.0)
        if args.fault_at < args.duration and not _settled(status, args.fault_joint):
            # the bus runs 5 s past the end: the diagnosis still due comes from those samples
            say(f"waiting up to {SETTLE_WAIT:g} s for module {args.fault_joint}'s diagnosis and the alarms' roles")
            deadline = time.monotonic() + SETTLE_WAIT
            while time.monotonic() < deadline and not _settled(status, args.fault_joint):
                time.sleep(0.5)
                with contextlib.suppress(NoAnswerError):
                    status = supervisor.health()
        with contextlib.suppress(NoAnswerError):
            events = supervisor.events()
    except KeyboardInterrupt:
        interrupted = True
        say("mrr demo: interrupted, stopping")
    except RuntimeError as exc:
        view.stop()
        print(f"mrr demo: error: {exc}", file=sys.stderr)
        if session is not None:
            session.close()
            session = None
        _stop_services(procs)
        return 1
    finally:
        view.stop()
        if session is not None:
            session.close()
        _stop_services(procs)
    # the faulty module's fault is primary; any other latched one is consequential of it
    faulty_ok = _attributed(status, args.fault_joint)
    if args.json:
        print(
            json.dumps(
                {"status": status.model_dump() if status else None, "events": [e.model_dump() for e in events]},
                indent=2,
            )
        )
    else:
        print("events:")
        for e in events:
            print(f"  {e.seq:3d} {e.kind:13s} module {e.module} {e.detail}")
        others = [v.module for v in status.modules if v.fault_latched and v.consequential_of] if status else []
        verdict = (
            f"detected on module {args.fault_joint}, primary"
            + (f"; module(s) {others} consequential of it" if others else "; no other module flagged")
            if faulty_ok
            else "NOT detected as expected"
        )
        if not interrupted:
            print(f"mrr demo: {args.fault} fault on joint {args.fault_joint} at t={args.fault_at} s {verdict}")
        print("mrr demo: all services stopped")
    if interrupted:
        return 130
    return 0 if faulty_ok or args.fault_at >= args.duration else 1
