"""Deployment commands: ``mrr secure-config`` (Zenoh configurations with passwords, an ACL and optional mTLS)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .args import UsageError, load_robot, module_ids, out_dir, robot_args

__all__ = ["register"]


def _cmd_secure_config(args: argparse.Namespace) -> int:
    from mrr_contract.zenoh_security import (
        TlsFiles,
        demo_passwords,
        random_passwords,
        roles,
        secured_deployment,
        write_deployment,
    )

    robot = load_robot(args, default="robots/paper_two_link_plus.yaml")
    modules = args.modules if args.modules is not None else [m.id for m in robot.modules]
    users = list(roles(robot.name, modules, args.prefix))
    passwords = demo_passwords(users) if args.demo_passwords else random_passwords(users)
    tls = None
    if args.tls_dir:
        tls = TlsFiles.in_dir(args.tls_dir)
        if not args.endpoint.startswith("tls/"):
            raise UsageError(f"--endpoint {args.endpoint!r}: with --tls-dir the endpoint must be tls/HOST:PORT")
    elif args.endpoint.startswith("tls/"):
        raise UsageError(f"--endpoint {args.endpoint!r}: a tls/ endpoint needs --tls-dir (the certificates)")
    if not modules:
        raise UsageError("--modules: give at least one module id")
    try:
        files = secured_deployment(robot.name, modules, passwords, args.prefix, args.endpoint, tls)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    for path in write_deployment(files, Path(args.out)):
        print(path)
    print(
        f"mrr secure-config: router.json5 for the router, one client file per user ({', '.join(users)})"
        + ("; demo passwords: for loopback tests only" if args.demo_passwords else ""),
        file=sys.stderr,
    )
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``secure-config``."""
    p = sub.add_parser(
        "secure-config",
        help="write Zenoh configurations for a secured deployment (passwords, ACL, optional mutual TLS)",
        description="Write the router's configuration (user/password authentication and an access-control list that "
        "denies by default), its password dictionary and one client configuration per user: bus, module<N>, "
        "agent<N>, host (a host of agents: mrr agent --module 1-32), supervisor, dashboard, operator, ros2. Start each "
        "service with --config <its file>. "
        "See docs/security.md.",
    )
    robot_args(p, default="the paper's robot with a third module, configs/robots/paper_two_link_plus.yaml")
    p.add_argument(
        "--modules", type=module_ids, metavar="IDS", help="module ids, e.g. 1,2,3 (default: the robot file's)"
    )
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the router's endpoint (default %(default)s)")
    p.add_argument(
        "--tls-dir",
        metavar="DIR",
        help="require mutual TLS with the certificates of scripts/make_certs.sh in DIR (relative: to --out)",
    )
    p.add_argument("--demo-passwords", action="store_true", help="fixed public passwords (loopback tests only)")
    p.add_argument("--out", required=True, type=out_dir, metavar="DIR", help="folder to write")
    p.set_defaults(func=_cmd_secure_config)
