"""ROS 2 conventions: ``ros2-diagnostics`` (the robot's health on ``/diagnostics``, over rmw_zenoh)."""

from __future__ import annotations

import argparse
import os

from mrr_contract.zenoh_session import add_zenoh_arguments

from .args import UsageError, load_robot, positive, robot_args

__all__ = ["register"]


def _domain_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a ROS 2 domain id (an integer >= 0)") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a ROS 2 domain id (an integer >= 0)")
    return value


def _node_name(text: str) -> str:
    from mrr_contract.ros2_graph import valid_node_name

    if not valid_node_name(text):
        raise argparse.ArgumentTypeError(f"{text!r}: a ROS 2 node name has letters, digits and '_', no leading digit")
    return text


def _cmd_ros2_diagnostics(args: argparse.Namespace) -> int:
    from live_view.ros2_diagnostics import run_ros2_diagnostics
    from mrr_contract.zenoh_session import zenoh_config

    robot = load_robot(args)
    domain_id = args.domain_id
    if domain_id is None:
        env = os.environ.get("ROS_DOMAIN_ID", "").strip()
        try:
            domain_id = _domain_id(env) if env else 0
        except argparse.ArgumentTypeError as exc:
            raise UsageError(f"ROS_DOMAIN_ID: {exc}") from None
    return run_ros2_diagnostics(
        robot.name,
        zenoh_config(args),
        domain_id=domain_id,
        period=args.period,
        prefix=args.prefix,
        node_name=args.node_name,
    )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``ros2-diagnostics``."""
    p = sub.add_parser(
        "ros2-diagnostics",
        help="publish the robot's health as ROS 2 /diagnostics (diagnostic_msgs/DiagnosticArray) over rmw_zenoh",
        description="One Zenoh session: every --period it asks the supervisor's health and puts it, as a "
        "diagnostic_msgs/msg/DiagnosticArray in CDR (one status for the robot, one per module), on rmw_zenoh's "
        "key of /diagnostics, with the liveliness tokens of a ROS 2 node and its publisher. ROS 2 tools over "
        "rmw_zenoh (RMW_IMPLEMENTATION=rmw_zenoh_cpp, Jazzy) on the same router see it: ros2 topic echo "
        "/diagnostics, rqt_robot_monitor, diagnostic_aggregator. Without an answer from the supervisor the robot "
        'is published STALE. README, "ROS 2: /diagnostics over rmw_zenoh".',
    )
    robot_args(p)
    p.add_argument(
        "--domain-id",
        type=_domain_id,
        default=None,
        help="ROS_DOMAIN_ID of the ROS 2 graph (default: $ROS_DOMAIN_ID, else 0)",
    )
    p.add_argument("--period", type=positive, default=1.0, help="publish every this long [s] (default 1)")
    p.add_argument(
        "--node-name",
        type=_node_name,
        default="mrr_diagnostics",
        help="the ROS 2 node's name (default mrr_diagnostics; one per robot on a domain)",
    )
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_ros2_diagnostics)
