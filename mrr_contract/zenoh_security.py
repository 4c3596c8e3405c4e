"""Zenoh configurations for a secured deployment: user/password authentication, an ACL per role, optional mTLS.

:func:`secured_deployment` writes, for one robot and its modules, the router's configuration,
its password dictionary and one client configuration per user. ``mrr secure-config`` is the
command; ``configs/zenoh/`` holds its output for the paper's robot (demo passwords, loopback).

The router denies everything by default and allows, per user (the ACL subject is the
authenticated user name; flows are seen from the router: ``ingress`` is what a user sends in,
``egress`` what the router passes out to it):

- ``bus``: the robot's bus (``mrr sim``, or a driver that speaks for every module) puts every
  module's samples and the topology, and answers ``sim/*`` queries;
- ``module<N>``: one module's own hardware: puts that module's samples only;
- ``agent<N>``: subscribes to module N's samples; puts module N's residuals (one at a time or batched) and
  health only; answers module N's ``status`` and ``reset``; holds the token ``agent/N``;
- ``host``: a host of agents (``mrr agent --module 1-32``) on one session: what every module's agent may,
  and a subscription to every module's samples (a host takes them on one:
  :func:`module_agent.service.one_subscription`);
- ``supervisor``: subscribes to every module's health and the topology, watches the agents'
  tokens, puts ``supervisor/event`` and answers the supervisor's queries;
- ``dashboard``: may only read: queries to the supervisor and to the agents' ``status``,
  subscriptions and liveliness (ROS 2's ``/diagnostics`` and graph tokens too); it can put nothing and
  answer nothing;
- ``operator``: a dashboard that may also ask for ``reset`` and reconfigure the simulated bus;
- ``ros2``: ``mrr ros2-diagnostics``: asks the supervisor's health, puts ``diagnostic_msgs`` on ROS 2's
  ``/diagnostics`` in rmw_zenoh's keys (``<domain>/diagnostics/...``, any domain) and holds its node's and
  publisher's graph tokens (``@ros2_lv/<domain>/...``).

A denied put gives its sender no error; it is dropped at the router, so no receiver sees it.
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .wire import Keys

__all__ = [
    "PATH_KEYS",
    "TlsFiles",
    "demo_passwords",
    "random_passwords",
    "roles",
    "secured_deployment",
    "write_deployment",
]

# configuration entries that name files: relative paths in a configuration file are taken
# relative to that file (see mrr_contract.zenoh_session.zenoh_config)
PATH_KEYS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
)

_ALL = ["ingress", "egress"]


def _rule(rid: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs}


def _put_rules(rid: str, key_exprs: list[str], base: str) -> list[dict[str, Any]]:
    """Put on ``key_exprs``: the puts going in, and the subscribers' declarations coming out, without which a
    declared publisher (it only sends where someone listens) would send nothing. A declaration passes only
    if its key lies within the rule's, so a wildcard subscriber (``module/*/health``) needs the whole base."""
    return [
        _rule(rid, ["ingress"], ["put"], key_exprs),
        _rule(f"{rid}-listeners", ["egress"], ["declare_subscriber"], [f"{base}/**"]),
    ]


def _reader_rules(name: str, k: Keys) -> list[dict[str, Any]]:
    """What a read-only client may do: ask, listen, watch."""
    b = k.base
    return [
        _rule(f"{name}-ask", ["ingress"], ["query"], [k.supervisor_health, k.supervisor_events, k.status("*")]),
        _rule(f"{name}-answers", ["egress"], ["reply"], [f"{b}/**"]),
        _rule(f"{name}-listen", ["ingress"], ["declare_subscriber"], [f"{b}/**"]),
        _rule(f"{name}-receive", ["egress"], ["put"], [f"{b}/**"]),
        _rule(f"{name}-watch", ["ingress"], ["declare_liveliness_subscriber", "liveliness_query"], [f"{b}/**"]),
        _rule(f"{name}-tokens", ["egress"], ["liveliness_token"], [f"{b}/**"]),
        # ROS 2's /diagnostics as mrr ros2-diagnostics puts it (any domain), and its graph
        _rule(f"{name}-ros2-listen", ["ingress"], ["declare_subscriber"], ["*/diagnostics/**"]),
        _rule(f"{name}-ros2-receive", ["egress"], ["put"], ["*/diagnostics/**"]),
        _rule(
            f"{name}-ros2-watch", ["ingress"], ["declare_liveliness_subscriber", "liveliness_query"], ["@ros2_lv/**"]
        ),
        _rule(f"{name}-ros2-graph", ["egress"], ["liveliness_token"], ["@ros2_lv/**"]),
    ]


def roles(robot: str, modules: Sequence[int], prefix: str = "mrr") -> dict[str, list[dict[str, Any]]]:
    """The ACL rules of every user, by user name."""
    k = Keys(robot, prefix)
    b = k.base
    out: dict[str, list[dict[str, Any]]] = {
        "bus": [
            *_put_rules("bus-samples", [f"{b}/module/*/sample", k.sim("topology")], b),
            _rule("bus-serve", ["ingress"], ["declare_queryable", "reply"], [f"{b}/sim/*"]),
            _rule("bus-asked", ["egress"], ["query"], [f"{b}/sim/*"]),
        ],
        "supervisor": [
            _rule("supervisor-listen", ["ingress"], ["declare_subscriber"], [k.all_health, k.sim("topology")]),
            _rule("supervisor-receive", ["egress"], ["put"], [k.all_health, k.sim("topology")]),
            _rule(
                "supervisor-watch", ["ingress"], ["declare_liveliness_subscriber", "liveliness_query"], [k.all_agents]
            ),
            _rule("supervisor-tokens", ["egress"], ["liveliness_token"], [k.all_agents]),
            _rule("supervisor-token", ["ingress"], ["liveliness_token"], [k.supervisor]),
            *_put_rules("supervisor-events", [k.supervisor_event], b),
            _rule(
                "supervisor-serve",
                ["ingress"],
                ["declare_queryable", "reply"],
                [k.supervisor_health, k.supervisor_events],
            ),
            _rule("supervisor-asked", ["egress"], ["query"], [k.supervisor_health, k.supervisor_events]),
        ],
        "dashboard": _reader_rules("dashboard", k),
        "operator": [
            *_reader_rules("operator", k),
            _rule("operator-act", ["ingress"], ["query"], [f"{b}/module/*/reset", f"{b}/sim/*"]),
        ],
        "ros2": [
            _rule("ros2-ask", ["ingress"], ["query"], [k.supervisor_health]),
            _rule("ros2-answers", ["egress"], ["reply"], [k.supervisor_health]),
            # rmw_zenoh's data key <domain>/<topic>/<type>/<hash> and its graph tokens (live_view.ros2_cdr)
            _rule("ros2-diagnostics", ["ingress"], ["put"], ["*/diagnostics/**"]),
            _rule("ros2-diagnostics-listeners", ["egress"], ["declare_subscriber"], ["*/diagnostics/**"]),
            _rule("ros2-graph", ["ingress"], ["liveliness_token"], ["@ros2_lv/**"]),
        ],
    }
    # a host of agents: one session with every module agent's rights, its one subscription to all their samples
    out["host"] = [
        _rule("host-listen", ["ingress"], ["declare_subscriber"], [k.sample("*")]),
        _rule("host-receive", ["egress"], ["put"], [k.sample("*")]),
        *_put_rules("host-publish", [key for m in modules for key in (k.residual(m), k.residuals(m), k.health(m))], b),
        _rule(
            "host-serve",
            ["ingress"],
            ["declare_queryable", "reply"],
            [key for m in modules for key in (k.status(m), k.reset(m))],
        ),
        _rule(
            "host-asked",
            ["egress"],
            ["query"],
            [*(key for m in modules for key in (k.status(m), k.reset(m))), k.status("*"), k.reset("*")],
        ),
        _rule("host-tokens", ["ingress"], ["liveliness_token"], [k.agent(m) for m in modules]),
    ]
    for m in modules:
        out[f"module{m}"] = _put_rules(f"module{m}-samples", [k.sample(m)], b)
        out[f"agent{m}"] = [
            _rule(f"agent{m}-listen", ["ingress"], ["declare_subscriber"], [k.sample(m)]),
            _rule(f"agent{m}-receive", ["egress"], ["put"], [k.sample(m)]),
            *_put_rules(f"agent{m}-publish", [k.residual(m), k.residuals(m), k.health(m)], b),
            _rule(f"agent{m}-serve", ["ingress"], ["declare_queryable", "reply"], [k.status(m), k.reset(m)]),
            # the wildcard forms too, so one query reaches every agent (a key must lie within a rule's)
            _rule(f"agent{m}-asked", ["egress"], ["query"], [k.status(m), k.reset(m), k.status("*"), k.reset("*")]),
            _rule(f"agent{m}-token", ["ingress"], ["liveliness_token"], [k.agent(m)]),
        ]
    return out


@dataclass(frozen=True)
class TlsFiles:
    """Certificate files for mutual TLS (paths as they should appear in the configurations)."""

    ca: str
    router_cert: str
    router_key: str
    client_cert: str
    client_key: str

    @classmethod
    def in_dir(cls, folder: str) -> TlsFiles:
        """The files ``scripts/make_certs.sh FOLDER`` writes."""
        d = folder.rstrip("/")
        return cls(f"{d}/ca.pem", f"{d}/router.pem", f"{d}/router-key.pem", f"{d}/client.pem", f"{d}/client-key.pem")


def _mtls(ca: str, side: str, cert: str, key: str) -> dict[str, Any]:
    """``transport/link`` for mutual TLS: the CA, and this side's (``listen`` or ``connect``) certificate and key."""
    return {
        "tls": {"root_ca_certificate": ca, f"{side}_certificate": cert, f"{side}_private_key": key, "enable_mtls": True}
    }


def secured_deployment(
    robot: str,
    modules: Sequence[int],
    passwords: dict[str, str],
    prefix: str = "mrr",
    endpoint: str = "tcp/127.0.0.1:7447",
    tls: TlsFiles | None = None,
) -> dict[str, str]:
    """File name -> text of the router configuration, its dictionary and one client configuration per user.

    Args:
        passwords: one per user of :func:`roles` (a user without one is refused).
        endpoint: where the router listens and the clients connect (``tls/...`` with ``tls``).
        tls: certificate files; the router then requires mutual TLS.
    """
    rules_by_user = roles(robot, modules, prefix)
    missing = sorted(set(rules_by_user) - set(passwords))
    if missing:
        raise ValueError(f"no password for user(s) {', '.join(missing)}")
    for user, pw in passwords.items():
        if ":" in user or not pw or "\n" in pw or ":" in pw:
            raise ValueError(f"user {user!r}: names and passwords must be non-empty and hold no ':' or newline")
    rules = [r for user_rules in rules_by_user.values() for r in user_rules]
    subjects = [{"id": user, "usernames": [user]} for user in rules_by_user]
    policies = [
        {"id": f"{user}-policy", "subjects": [user], "rules": [r["id"] for r in user_rules]}
        for user, user_rules in rules_by_user.items()
    ]
    router: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": "credentials.txt"}}},
        "access_control": {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        },
    }
    if tls is not None:
        router["transport"]["link"] = _mtls(tls.ca, "listen", tls.router_cert, tls.router_key)
    head = (
        f"// mrr secure-config: the router of robot {robot!r} (modules {list(modules)}); "
        "relative paths are taken from this file's folder.\n"
    )
    files = {"router.json5": head + json.dumps(router, indent=2) + "\n"}
    files["credentials.txt"] = "".join(f"{user}:{passwords[user]}\n" for user in rules_by_user)
    for user in rules_by_user:
        client: dict[str, Any] = {
            "mode": "client",
            "connect": {"endpoints": [endpoint]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"user": user, "password": passwords[user]}}},
        }
        if tls is not None:
            client["transport"]["link"] = _mtls(tls.ca, "connect", tls.client_cert, tls.client_key)
        files[f"{user}.json5"] = (
            f"// mrr secure-config: client {user!r} of robot {robot!r}; its rights are the router's ACL policy "
            f"'{user}-policy'.\n" + json.dumps(client, indent=2) + "\n"
        )
    return files


def demo_passwords(users: Sequence[str]) -> dict[str, str]:
    """Fixed, public passwords: for the shipped loopback configurations and tests only."""
    return {u: f"{u}-demo-password" for u in users}


def random_passwords(users: Sequence[str]) -> dict[str, str]:
    return {u: secrets.token_urlsafe(18) for u in users}


def write_deployment(files: dict[str, str], out: Path) -> list[Path]:
    """Write ``files`` into ``out``; the dictionary and the clients' files (they hold passwords) as 0600."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in files.items():
        path = out / name
        mode = 0o644 if name == "router.json5" else 0o600
        # created with its mode (never readable by others, not even for a moment); an old file is replaced
        path.unlink(missing_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        written.append(path)
    return written
