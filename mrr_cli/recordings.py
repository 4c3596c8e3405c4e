"""Recordings of a running robot: ``record`` (everything under its keys into MCAP) and ``replay`` (a log onto Zenoh)."""

from __future__ import annotations

import argparse
from pathlib import Path

from mrr_contract.zenoh_session import add_zenoh_arguments

from .args import (
    UsageError,
    finite,
    load_robot,
    module_ids,
    nonnegative,
    out_file,
    positive,
    robot_args,
    warn_about,
)

__all__ = ["register"]


def _cmd_record(args: argparse.Namespace) -> int:
    from live_view.recorder import run_recorder
    from mrr_contract.zenoh_session import zenoh_config

    if Path(args.out).suffix.lower() != ".mcap":
        raise UsageError(f"--out {args.out}: an MCAP recording's name ends in .mcap (e.g. RUN.mcap)")
    robot = load_robot(args)
    return run_recorder(
        robot.name,
        zenoh_config(args),
        args.out,
        prefix=args.prefix,
        duration=args.duration,
        health_period=args.health_period,
    )


def _cmd_replay(args: argparse.Namespace) -> int:
    from live_view.replayer import load_samples, plan_replay, run_replayer
    from mrr_contract.zenoh_session import zenoh_config

    if args.t_from is not None and args.t_to is not None and args.t_from > args.t_to:
        raise UsageError(f"--from {args.t_from:g} is after --to {args.t_to:g}")
    robot = load_robot(args)
    conf = zenoh_config(args)
    from mrr_contract.ros2_bags import is_rosbag

    if is_rosbag(args.samples):
        from live_view.ros2_replayer import run_rosbag_replay

        if args.modules or args.t_from is not None or args.t_to is not None:
            raise UsageError("a rosbag2 log replays whole: --modules, --from and --to are for sample logs")
        return run_rosbag_replay(args.samples, robot, conf, speed=0.0 if args.fast else args.speed)
    log, seq = load_samples(args.samples)
    warn_about("replay", [log])
    try:
        plan = plan_replay(log, seq, modules=args.modules, t_from=args.t_from, t_to=args.t_to)
    except ValueError as exc:  # a module the log does not hold, an empty window
        option = "--modules" if args.modules and "not in" in str(exc) else "--from/--to"
        raise UsageError(f"{option}: {exc}") from None
    speed = 0.0 if args.fast else args.speed
    return run_replayer(plan, robot.name, conf, prefix=args.prefix, speed=speed)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``record`` and ``replay``."""
    p = sub.add_parser(
        "record",
        help="record everything under the robot's keys into an MCAP file (Foxglove opens it)",
        description="Subscribe to <prefix>/<robot>/** and write every put as JSON on its topic (/module/1/sample, "
        "/module/1/residual, /module/1/health, /supervisor/event, /sim/topology; payloads that are no valid message "
        "on /rejected), and the supervisor's health, asked every --health-period, on /supervisor/health. The file is "
        "written as OUT.part and renamed to OUT when finished: on SIGINT/SIGTERM or after --duration. "
        "mrr detect --samples and mrr replay --samples read it.",
    )
    p.add_argument("--out", required=True, type=out_file, metavar="RUN.mcap", help="MCAP file to write")
    p.add_argument(
        "--duration", type=positive, metavar="S", help="stop after this many seconds [s] (default: on Ctrl-C)"
    )
    p.add_argument(
        "--health-period",
        type=nonnegative,
        metavar="S",
        default=0.5,
        help="ask the supervisor's health every this many seconds [s] (default 0.5; 0: never)",
    )
    robot_args(p)
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_record)

    p = sub.add_parser(
        "replay",
        help="publish a recorded log's samples onto Zenoh, as the module hardware would",
        description="Put the samples of a CSV log (.csv, .csv.gz) or an MCAP recording (.mcap) on "
        "<prefix>/<robot>/module/<id>/sample (SampleMsg, msgpack), paced by their time t at --speed, with seq as "
        "recorded (MCAP) or 1, 2, ... per module (CSV); a TopologyMsg of the replayed modules on sim/topology at "
        "the start and every second. Agents and the supervisor see them as a live robot's.",
    )
    p.add_argument(
        "--samples", required=True, metavar="LOG", help="sample log: .csv, .csv.gz or an MCAP recording (.mcap)"
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed",
        type=nonnegative,
        default=1.0,
        help="times real time (default 1: real time; 0: as fast as possible)",
    )
    pace.add_argument("--fast", action="store_true", help="as fast as possible (--speed 0)")
    p.add_argument("--modules", type=module_ids, metavar="IDS", help="replay these modules only, e.g. 1,2")
    p.add_argument("--from", dest="t_from", type=finite, metavar="T", help="from sample time T on [s] (inclusive)")
    p.add_argument("--to", dest="t_to", type=finite, metavar="T", help="up to sample time T [s] (inclusive)")
    robot_args(p)
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_replay)
