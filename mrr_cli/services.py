"""The services, each its own process on Zenoh: ``router``, ``agent``, ``supervisor``, ``sim``; and ``demo``.

Each runs until SIGINT or SIGTERM, then closes its session.
"""

from __future__ import annotations

import argparse
import json

from mrr_contract.kinds import FAULT_KINDS
from mrr_contract.zenoh_session import add_zenoh_arguments

from .args import (
    UsageError,
    count,
    load_robot,
    module_ids,
    module_set,
    nonnegative,
    nonnegative_int,
    positive,
    robot_args,
)

__all__ = ["register"]


def _cmd_router(args: argparse.Namespace) -> int:
    import zenoh

    from mrr_contract.errors import ConfigError
    from mrr_contract.runtime import service_logger, stop_on_signals
    from mrr_contract.zenoh_session import zenoh_config

    stop = stop_on_signals()
    log = service_logger("router")
    conf = zenoh_config(args)
    if args.uplink:
        # puts leaving through the link to another host are dropped when it is congested or cut: a blocking put
        # (the bus's samples) would otherwise hold up every link of this router for up to Zenoh's
        # block/wait_before_close (5 s), this host's own agents included
        rules = json.loads(conf.get_json("qos/network")) or []
        rules.append(
            {
                "interfaces": args.uplink,
                "flows": ["egress"],
                "messages": ["put"],
                "overwrite": {"congestion_control": "drop"},
            }
        )
        conf.insert_json5("qos/network", json.dumps(rules))
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:  # a port in use, a certificate or a dictionary file missing
        raise ConfigError("mrr router", [("", f"cannot start: {exc}")]) from None
    with session:
        listen = json.loads(conf.get_json("listen/endpoints"))
        # Zenoh's default is a map of endpoints per mode; an explicit --listen a list
        endpoints = listen.get("router", []) if isinstance(listen, dict) else listen
        log.info("listening on %s", ", ".join(endpoints) if endpoints else "Zenoh's default endpoints")
        stop.wait()
    return 0


def _cmd_agent(args: argparse.Namespace) -> int:
    from module_agent.service import CHECKPOINT_FIELD, run_agent
    from mrr_contract.config import check_detector_for_robot, load_detector_config
    from mrr_contract.wire import RESIDUAL_BATCH_MAX
    from mrr_contract.zenoh_session import zenoh_config

    robot = load_robot(args)
    if args.source == "ros2":
        if robot.ros2 is None:
            raise UsageError(f"--source ros2: {robot.source} has no ros2: block (its topics and joints)")
        if args.module is None:
            args.module = sorted(robot.ros2.joints)
        unmapped = [m for m in args.module if m not in robot.ros2.joints]
        if unmapped:
            raise UsageError(f"--module: module(s) {unmapped} have no joint in the robot file's ros2.joints")
    elif args.module is None:
        raise UsageError("--module is needed (a module id, or ids and ranges: 1, 1-32, 1,3,5-7)")
    known = {m.id for m in robot.modules}
    missing = [m for m in args.module if m not in known]
    if missing:
        raise UsageError(f"--module: module(s) {missing} are not in the robot file, which has {sorted(known)}")
    if args.checkpoint and len(args.module) > 1 and CHECKPOINT_FIELD not in args.checkpoint:
        raise UsageError(
            f"--checkpoint {args.checkpoint}: {len(args.module)} modules would share one file; put {CHECKPOINT_FIELD} "
            f"in its name (e.g. agent{CHECKPOINT_FIELD}.ckpt.json)"
        )
    if args.residual_batch > 1 and args.residual_every > 1:
        raise UsageError(
            f"--residual-batch {args.residual_batch} and --residual-every {args.residual_every}: batch every "
            "residual, or thin them, not both"
        )
    if args.residual_batch > RESIDUAL_BATCH_MAX:
        raise UsageError(f"--residual-batch {args.residual_batch}: a batch holds at most {RESIDUAL_BATCH_MAX}")
    detector = load_detector_config(args.detector)
    # an agent needs settings for its own modules only
    check_detector_for_robot(detector, robot, args.detector or "the paper's detector settings", modules=args.module)
    return run_agent(
        args.module[0] if len(args.module) == 1 else args.module,
        robot,
        detector,
        zenoh_config(args),
        prefix=args.prefix,
        heartbeat=args.heartbeat,
        stale_timeout=args.stale_timeout,
        checkpoint=args.checkpoint,
        checkpoint_period=args.checkpoint_period,
        checkpoint_max_age=args.checkpoint_max_age,
        residual_every=args.residual_every,
        source=args.source,
        residual_batch=args.residual_batch,
    )


def _cmd_supervisor(args: argparse.Namespace) -> int:
    from mrr_contract.zenoh_session import zenoh_config
    from supervisor.service import run_supervisor

    robot = load_robot(args)
    expected = args.expect if args.expect is not None else [m.id for m in robot.modules]
    return run_supervisor(
        robot.name,
        zenoh_config(args),
        expected=expected,
        events_file=args.events_file,
        prefix=args.prefix,
        stale_timeout=args.stale_timeout,
    )


def _cmd_sim(args: argparse.Namespace) -> int:
    from mrr_contract.scenario import ScenarioConfig, load_scenario
    from mrr_contract.zenoh_session import zenoh_config
    from sim_bus.service import run_sim

    inventory = load_robot(args, default="robots/paper_two_link_plus.yaml")
    scenario = load_scenario(args.scenario) if args.scenario else ScenarioConfig()
    initial = args.modules or len(inventory.modules)
    if not 1 <= initial <= len(inventory.modules):
        raise UsageError(f"--modules {initial}: the robot file has {len(inventory.modules)} modules")
    if args.ros2 and inventory.ros2 is None:
        raise UsageError(f"--ros2: {inventory.source} has no ros2: block (its topics and joints)")
    return run_sim(
        inventory, initial, scenario, zenoh_config(args), prefix=args.prefix, duration=args.duration, ros2=args.ros2
    )


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    return run_demo(args)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``agent``, ``supervisor``, ``sim``, ``demo`` and ``router``."""
    p = sub.add_parser(
        "agent",
        help="run one module's fault detection agent on Zenoh (or host many: --module 1-32)",
        description="Subscribe to one module's samples, run its detector, publish residuals and health, "
        "declare a liveliness token, answer status and reset queries. With several modules (--module 1-32, "
        "1,3,5-7) one process hosts an agent per module on one Zenoh session; on the wire each is its own agent "
        "(docs/deployment.md: one process per module, or a host).",
    )
    p.add_argument(
        "--module",
        type=module_set,
        metavar="IDS",
        help="module id, or ids and ranges for a host of many: 1, 1-32, 1,3,5-7 (with --source ros2, default: "
        "every module the robot file's ros2.joints maps)",
    )
    p.add_argument(
        "--source",
        choices=("mrr", "ros2"),
        default="mrr",
        help="where the samples come from: each module's SampleMsg key (mrr, the default), or a ROS 2 robot's "
        "JointState and command topics over rmw_zenoh, as the robot file's ros2: block maps them",
    )
    robot_args(p)
    p.add_argument(
        "--detector",
        metavar="DETECTOR.yaml",
        help="detector settings (default: configs/detectors/paper_two_link.yaml, the study's best)",
    )
    p.add_argument("--heartbeat", type=positive, default=0.25, help="health heartbeat period [s] (default 0.25)")
    p.add_argument("--stale-timeout", type=positive, default=1.0, help="STALE after this long without samples [s]")
    p.add_argument(
        "--checkpoint",
        metavar="FILE",
        help="resume from / save the detector's state in FILE; a host's names one per module with {module}, "
        "e.g. agent{module}.ckpt.json",
    )
    p.add_argument("--checkpoint-period", type=positive, default=1.0, help="save every this many seconds (default 1)")
    p.add_argument(
        "--checkpoint-max-age", type=positive, default=300.0, help="refuse an older checkpoint [s] (default 300)"
    )
    p.add_argument(
        "--residual-every",
        type=count,
        default=1,
        metavar="N",
        help="publish one residual per N samples: the one of largest |e| among them, and at once a sample whose "
        "fault flag changed; health and faults are not delayed. The dashboard's plots keep every peak (their "
        "20 ms buckets keep the largest |e|) but lose the samples between. Default 1: every residual",
    )
    p.add_argument(
        "--residual-batch",
        type=count,
        default=1,
        metavar="N",
        help="publish every residual, N to a message on module/<id>/residuals (ResidualBatchMsg); a batch goes "
        "out at once with a sample whose fault flag changed, and at each heartbeat with what it holds. What a "
        "host of many modules needs to send every residual (docs/protocol.md). Not with --residual-every. "
        "Default 1: one message per residual on module/<id>/residual",
    )
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_agent)

    p = sub.add_parser(
        "supervisor",
        help="discover agents, aggregate health, keep the event history",
        description="Find agents through liveliness, aggregate their health (worst child wins), record events "
        "(joined, left, fault, stale, recovered, ...) to disk, answer health and events queries.",
    )
    robot_args(p)
    p.add_argument(
        "--expect",
        type=module_ids,
        metavar="IDS",
        help="expected module ids, e.g. 1,2 or 1-7 (default: the robot file's)",
    )
    p.add_argument("--events-file", metavar="FILE", help="JSON-lines event history, kept across restarts")
    p.add_argument("--stale-timeout", type=positive, default=1.0, help="STALE after this long without health [s]")
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_supervisor)

    p = sub.add_parser(
        "sim",
        help="run the simulated robot in real time on Zenoh",
        description="Publish each module's samples as its hardware would (1 kHz), answer inject/plug/unplug/state "
        "queries. The robot file is the inventory: the chain starts with --modules of them.",
    )
    robot_args(p, default="the paper's robot with a third module, configs/robots/paper_two_link_plus.yaml")
    p.add_argument("--modules", type=count, metavar="N", help="start with the first N modules (default: all)")
    p.add_argument("--scenario", metavar="SCENARIO.yaml", help="rate, noise, gains, trajectories, faults")
    p.add_argument("--duration", type=positive, help="stop after this much simulated time [s]")
    p.add_argument(
        "--ros2",
        action="store_true",
        help="publish as a ROS 2 arm: sensor_msgs/JointState and the controller's commands on rmw_zenoh's keys, as "
        "the robot file's ros2: block maps the joints (mrr agent --source ros2 reads them), instead of each "
        "module's samples",
    )
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_sim)

    p = sub.add_parser(
        "demo",
        help="the main job: every service on loopback, the paper's fault, a hot-plug, the live view",
        description="Start router, supervisor, one agent per module and the simulated bus as separate processes on "
        "loopback; plug a third module and unplug it; inject the paper's fault, and a short jolt on the other joint "
        "just after; show the supervisor's view with each fault's diagnosis and role; print the events; stop "
        "everything.",
    )
    p.add_argument("--duration", type=positive, default=31.0, help="simulated seconds to run (default 31)")
    p.add_argument("--fault", choices=FAULT_KINDS, default="ramp")
    p.add_argument("--fault-joint", type=int, choices=(1, 2), default=1)
    p.add_argument("--fault-at", type=nonnegative, default=29.0, help="[s] (default 29, as the paper)")
    p.add_argument("--plug-at", type=nonnegative, default=8.0, help="plug module 3 at [s]")
    p.add_argument("--unplug-at", type=nonnegative, default=18.0, help="unplug it at [s]")
    p.add_argument(
        "--no-jolt",
        action="store_true",
        help="leave out the 30 ms jolt on the other joint 0.15 s after the fault (it shows a consequential alarm)",
    )
    p.add_argument("--logs", metavar="DIR", help="keep the services' logs here (default: a temporary folder)")
    p.add_argument("--json", action="store_true", help="print the final status and the events as JSON")
    p.add_argument(
        "--no-live",
        action="store_true",
        help="print the view as a line a second even in a terminal (default there: one table redrawn in place)",
    )
    p.add_argument(
        "--router-port",
        type=nonnegative_int,
        help="the router's port on 127.0.0.1 (default 7447, Zenoh's, where every mrr command looks, when it is free; "
        "else a free one, printed with the option the other commands then need; 0: a free one)",
    )
    p.add_argument(
        "--dashboard-port", type=nonnegative_int, default=0, help="the dashboard's port (default: a free one)"
    )
    p.add_argument(
        "--host-agents",
        action="store_true",
        help="run modules 1 and 2's agents in one process (mrr agent --module 1,2) instead of one each",
    )
    p.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    p.add_argument("--no-foxglove", action="store_true", help="do not start the Foxglove bridge")
    p.add_argument(
        "--secure",
        action="store_true",
        help="run under configs/zenoh: passwords and the ACL, one user per service (docs/security.md)",
    )
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "router",
        help="run an embedded Zenoh router",
        description="A Python Zenoh session in router mode, for deployments without zenohd.",
    )
    p.add_argument(
        "--uplink",
        action="append",
        default=[],
        metavar="IFACE",
        help="a network interface to another host's router (repeatable): puts leaving through it are dropped when "
        "it is congested or cut, so that a slow or broken link never holds up this host's own traffic "
        "(docs/deployment.md, 'Two hosts')",
    )
    add_zenoh_arguments(p, default_mode="router")
    p.set_defaults(func=_cmd_router)
