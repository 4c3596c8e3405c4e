"""Commands that ask the running services: ``status``, ``events`` (the supervisor); ``inject``, ``plug``,
``unplug`` (the simulated bus). Each opens a session, asks through :mod:`mrr_contract.client`, prints."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from mrr_contract.kinds import FAULT_KINDS

from .args import (
    finite,
    fraction,
    load_robot,
    module_id,
    nonnegative,
    nonnegative_int,
    positive,
    print_table,
    query_args,
)

if TYPE_CHECKING:
    from pydantic import BaseModel

    from mrr_contract.client import SimClient
    from mrr_contract.scenario import FaultConfig

__all__ = ["describe_sim_reply", "register"]


def _cmd_status(args: argparse.Namespace) -> int:
    from mrr_contract.client import SupervisorClient
    from mrr_contract.wire import Level

    with SupervisorClient.open(
        args, robot=load_robot(args).name, prefix=args.prefix, timeout=args.timeout
    ) as supervisor:
        snap = supervisor.health()
    if args.json:
        print(json.dumps(snap.model_dump(), indent=2))
        return 0
    print(f"robot {snap.robot}: {Level(snap.level).name} - {snap.message}")
    print_table(
        ["module", "level", "state", "present", "expected", "detected at [s]", "message"],
        [
            [
                v.module,
                Level(v.level).name,
                v.state,
                "yes" if v.present else "no",
                "yes" if v.expected else "no",
                f"{v.detection_time:.3f}" if v.detection_time is not None else "-",
                v.message,
            ]
            for v in snap.modules
        ],
        text_last=True,
    )
    return 0


def _cmd_events(args: argparse.Namespace) -> int:
    from mrr_contract.client import SupervisorClient

    with SupervisorClient.open(
        args, robot=load_robot(args).name, prefix=args.prefix, timeout=args.timeout
    ) as supervisor:
        events = supervisor.events(since=args.since)
    if args.json:
        print(json.dumps([e.model_dump() for e in events], indent=2))
        return 0
    print_table(
        ["seq", "t [s]", "time (UTC)", "event", "module", "detected at [s]", "detail"],
        [
            [
                e.seq,
                f"{e.t:.3f}" if e.t is not None else "-",
                time.strftime("%H:%M:%S", time.gmtime(e.stamp)) + f".{int(e.stamp % 1 * 1000):03d}",
                e.kind,
                e.module,
                f"{e.detection_time:.3f}" if e.detection_time is not None else "-",
                e.detail,
            ]
            for e in events
        ],
        text_last=True,
    )
    return 0


def _fault_size(f: FaultConfig) -> str:
    """A scheduled fault's size in words (what its kind takes)."""
    if f.kind == "ramp":
        return f"{f.rate:g} Nm/s"
    if f.kind == "saturation":
        return f"level {f.level:g} Nm"
    if f.kind == "bias":
        return f"{f.size:g} Nm"
    if f.kind == "gain_loss":
        return f"gain {f.gain:g}"
    return "no torque delivered"  # free_swing


def describe_sim_reply(reply: BaseModel, unplugged: int | None = None) -> str:
    """The simulated bus's answer to an inject, plug or unplug (of module ``unplugged``), in words (a refusal: its
    reason)."""
    from mrr_contract.wire import InjectReply, PlugReply, SimReply, UnplugReply

    if isinstance(reply, SimReply) and not reply.ok:
        return f"refused: {reply.error}"
    if isinstance(reply, InjectReply) and reply.fault is not None:
        f = reply.fault
        until = f" to t = {f.end:.3f} s" if f.end is not None else ", lasting"
        return f"{f.kind} fault on module {f.module} ({_fault_size(f)}) from t = {f.onset:.3f} s{until}"
    chain = ", ".join(map(str, getattr(reply, "modules", [])))
    if isinstance(reply, PlugReply):
        return f"module {reply.module} plugged at the tip; the chain is now {chain}"
    if isinstance(reply, UnplugReply):
        return f"module {unplugged} unplugged; the chain is now {chain}"
    return str(reply.model_dump(exclude={"error"}))


def _sim_request(args: argparse.Namespace, ask: Callable[[SimClient], BaseModel]) -> int:
    """Ask the simulator; print its answer in words, or as JSON with ``--json`` (a refusal too, then exit 2 with
    its reason)."""
    from mrr_contract.client import RequestRefusedError, SimClient

    with SimClient.open(args, robot=load_robot(args).name, prefix=args.prefix, timeout=args.timeout) as sim:
        try:
            answer = ask(sim)
        except RequestRefusedError as exc:
            if args.json:
                print(json.dumps(exc.reply.model_dump(mode="json", include={"ok", "error"})))
            raise
    if args.json:
        print(json.dumps(answer.model_dump(mode="json", exclude={"error"})))
    else:
        print(f"mrr {args.command}: {describe_sim_reply(answer, getattr(args, 'module', None))}")
    return 0


def _cmd_inject(args: argparse.Namespace) -> int:
    return _sim_request(
        args,
        lambda sim: sim.inject(
            args.module,
            args.kind,
            in_=args.in_,
            for_=args.for_,
            rate=args.rate,
            level=args.level,
            size=args.size,
            gain=args.gain,
        ),
    )


def _cmd_plug(args: argparse.Namespace) -> int:
    return _sim_request(args, lambda sim: sim.plug())


def _cmd_unplug(args: argparse.Namespace) -> int:
    return _sim_request(args, lambda sim: sim.unplug(args.module))


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``status``, ``events``, ``inject``, ``plug`` and ``unplug``."""
    p = sub.add_parser(
        "status",
        help="print the supervisor's aggregated health",
        description="Query and print the supervisor's aggregated health.",
    )
    query_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_status)

    p = sub.add_parser(
        "events",
        help="print the supervisor's event history",
        description="Query and print the supervisor's event history.",
    )
    query_args(p)
    p.add_argument("--since", type=nonnegative_int, default=0, metavar="SEQ", help="only events after this seq number")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_events)

    p = sub.add_parser("inject", help="inject an actuator fault into the running simulator")
    p.add_argument("--module", type=module_id, required=True, metavar="ID")
    p.add_argument("--kind", choices=FAULT_KINDS, required=True)
    p.add_argument("--in", dest="in_", type=nonnegative, default=0.0, metavar="S", help="start in S simulated seconds")
    p.add_argument("--for", dest="for_", type=positive, metavar="S", help="end after S seconds (default: lasting)")
    p.add_argument("--rate", type=finite, default=1.0, help="ramp rate [Nm/s]")
    p.add_argument("--level", type=positive, help="saturation level [Nm]")
    p.add_argument("--size", type=finite, default=0.0, help="bias: what the output lacks [Nm]")
    p.add_argument("--gain", type=fraction, default=0.5, help="gain_loss: the fraction delivered (default 0.5)")
    query_args(p)
    p.add_argument("--json", action="store_true", help="print the simulator's answer as JSON")
    p.set_defaults(func=_cmd_inject)

    p = sub.add_parser("plug", help="plug the next module of the inventory into the running simulator")
    query_args(p)
    p.add_argument("--json", action="store_true", help="print the simulator's answer as JSON")
    p.set_defaults(func=_cmd_plug)

    p = sub.add_parser("unplug", help="unplug the distal module from the running simulator")
    p.add_argument("--module", type=module_id, required=True, metavar="ID")
    query_args(p)
    p.add_argument("--json", action="store_true", help="print the simulator's answer as JSON")
    p.set_defaults(func=_cmd_unplug)
