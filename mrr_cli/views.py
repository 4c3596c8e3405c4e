"""Live views of a running robot: ``dashboard`` (a page in the browser) and ``foxglove`` (the Foxglove bridge)."""

from __future__ import annotations

import argparse
import os
import re

from mrr_contract.zenoh_session import add_zenoh_arguments

from .args import UsageError, count, load_robot, positive, robot_args

__all__ = ["register"]


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: a port is 0 (any free one) to 65535")
    return port


def _listen_args(p: argparse.ArgumentParser, port: int) -> None:
    """``--host`` (loopback by default) and ``--port`` of a view's server."""
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, loopback)")
    p.add_argument("--port", type=_port, default=port, help=f"port to listen on (default {port}; 0: any free one)")


def _window(text: str) -> float:
    window = positive(text)
    if window < 0.1:  # five of the traces' 20 ms buckets
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: a plot shows at least 0.1 s")
    return window


def _cmd_dashboard(args: argparse.Namespace) -> int:
    from live_view.dashboard import ROLES, TlsRequiredError, role_of_config, run_dashboard, tls_context
    from live_view.hosts import is_loopback
    from mrr_contract.zenoh_session import zenoh_config

    robot = load_robot(args)
    conf = zenoh_config(args)
    user = role_of_config(conf)
    role = args.role or (user if user in ROLES else "dashboard")
    if user is not None and role != user and role == "operator":
        # the secured router would refuse the operator's requests anyway: say so before the page offers them
        raise UsageError(
            f"--role operator: {args.config} logs in as {user!r}, not 'operator'; give the operator's client file"
        )
    token = args.token or os.environ.get("MRR_DASHBOARD_TOKEN") or None
    if token is not None and not re.fullmatch(r"[A-Za-z0-9._~-]{8,}", token):
        what = "--token" if args.token else "$MRR_DASHBOARD_TOKEN"
        raise UsageError(
            f"{what}: use 8 or more letters, digits and . _ ~ - (it goes into an address and a cookie as it is)"
        )
    if (args.tls_cert is None) != (args.tls_key is None):
        raise UsageError("--tls-cert and --tls-key go together: the certificate and its private key")
    tls = None
    if args.tls_cert is not None:
        try:
            tls = tls_context(args.tls_cert, args.tls_key)
        except ValueError as exc:
            raise UsageError(f"--tls-cert/--tls-key: {exc}") from None
    if tls is not None and not is_loopback(args.host) and token is None:
        print(f"mrr dashboard: {args.host} is not loopback: every request needs the token in the address printed")
    try:
        return run_dashboard(
            robot.name,
            conf,
            host=args.host,
            port=args.port,
            role=role,
            token=token,
            prefix=args.prefix,
            window=args.window,
            tls=tls,
        )
    except TlsRequiredError as exc:  # said before anything started
        raise UsageError(f"--host {exc}") from None


def _register_dashboard(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "dashboard",
        help="serve a live page of the robot: modules, residual plots, events; an operator resets and injects",
        description="One Zenoh session and a small web server: the chain of modules with their levels, states and "
        "diagnoses, a live plot per module of e against +-threshold and tau_f against tau_f_hat, and the event "
        "history, newest first. The operator role also resets a latched fault and, with the simulator, injects a "
        "fault and plugs or unplugs a module. Open the address it prints.",
    )
    robot_args(p)
    _listen_args(p, 8080)
    p.add_argument(
        "--role",
        choices=("dashboard", "operator"),
        help="what the page may do: dashboard (look) or operator (also reset, inject, plug, unplug); default: the "
        "user of --config when it is one of those, else dashboard",
    )
    p.add_argument(
        "--token",
        help="the token every request must carry (default: $MRR_DASHBOARD_TOKEN; off loopback, a random one)",
    )
    p.add_argument(
        "--window", type=_window, default=10.0, help="sample time each plot shows [s] (default 10; at least 0.1)"
    )
    p.add_argument(
        "--tls-cert", metavar="PEM", help="serve HTTPS with this certificate (needed off loopback; with --tls-key)"
    )
    p.add_argument("--tls-key", metavar="PEM", help="the private key of --tls-cert")
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_dashboard)


def _cmd_foxglove(args: argparse.Namespace) -> int:
    from live_view.foxglove_bridge import run_foxglove
    from mrr_contract.zenoh_session import zenoh_config

    robot = load_robot(args)
    return run_foxglove(
        robot.name,
        zenoh_config(args),
        host=args.host,
        port=args.port,
        prefix=args.prefix,
        decimate=args.decimate,
        health_period=args.health_period,
    )


def _register_foxglove(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "foxglove",
        help="bridge the robot's keys to Foxglove (WebSocket): residuals, health, diagnoses, events",
        description="One Zenoh session and a Foxglove WebSocket server (foxglove-sdk): each put under the robot's "
        "keys becomes a JSON message with a JSON schema on its topic (/module/1/residual, /supervisor/event, ...; a "
        "module's 1 kHz samples and residuals while a client watches them), "
        "the supervisor's health is asked twice a second (/supervisor/health), and derived topics feed the panels "
        'of configs/foxglove/mrr_layout.json (README, "Foxglove"). In Foxglove: Open connection, Foxglove '
        "WebSocket, the address it prints (foxglove: ws://HOST:PORT). The protocol has no authentication here: it "
        "listens on loopback unless --host says otherwise.",
    )
    robot_args(p)
    _listen_args(p, 8765)
    p.add_argument(
        "--decimate",
        type=count,
        default=1,
        metavar="N",
        help="keep every N-th sample and residual of each module (default 1: all, 1 kHz); health and events never",
    )
    p.add_argument(
        "--health-period", type=positive, default=0.5, help="ask the supervisor's health every this long [s]"
    )
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_foxglove)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``dashboard`` and ``foxglove``."""
    _register_dashboard(sub)
    _register_foxglove(sub)
