"""One helper that turns ``--mode/--connect/--listen/--config`` into a ``zenoh.Config``, as Zenoh's own tools do.

Every service takes these options and works against the embedded router (``mrr router``)
or a real ``zenohd``. Multicast scouting is off unless a ``--config`` file turns it on:
explicit endpoints are reliable in containers and on shared machines.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import ConfigError, MrrError

if TYPE_CHECKING:  # zenoh is imported where a session is made: the CLI starts without it
    import zenoh

__all__ = [
    "CONNECT_ENV",
    "DEFAULT_ENDPOINT",
    "RouterUnreachableError",
    "add_zenoh_arguments",
    "client_config",
    "default_endpoints",
    "msgpack_encoding",
    "open_session",
    "reply_error",
    "zenoh_config",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
# where a client connects when no --connect (nor a configuration file's endpoints) says: a comma-separated list of
# endpoints, as ``mrr demo`` prints it when Zenoh's default port is taken
CONNECT_ENV = "MRR_CONNECT"


def default_endpoints() -> list[str]:
    """The endpoints a client connects to by default: ``$MRR_CONNECT``'s, else :data:`DEFAULT_ENDPOINT`."""
    listed = [e.strip() for e in os.environ.get(CONNECT_ENV, "").split(",") if e.strip()]
    return listed or [DEFAULT_ENDPOINT]


def add_zenoh_arguments(parser: argparse.ArgumentParser, default_mode: str = "client") -> None:
    """Add ``--mode``, ``--connect``, ``--listen``, ``--config`` (Zenoh's conventions) to ``parser``."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--mode",
        choices=("client", "peer", "router"),
        default=default_mode,
        help=f"session mode (default {default_mode})",
    )
    g.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default ${CONNECT_ENV}, else {DEFAULT_ENDPOINT}; none when "
        "--listen is given)",
    )
    g.add_argument(
        "--listen", "-l", action="append", default=[], metavar="ENDPOINT", help="endpoint to listen on, repeatable"
    )
    g.add_argument(
        "--config", "-c", metavar="FILE", help="Zenoh JSON5 configuration file (the options above override it)"
    )


def zenoh_config(args: argparse.Namespace) -> zenoh.Config:
    """The ``zenoh.Config`` the options describe.

    Raises:
        ConfigError: a configuration file or an option Zenoh refuses, named.
    """
    import zenoh  # noqa: PLC0415 - see the TYPE_CHECKING import

    try:
        conf = zenoh.Config.from_file(args.config) if args.config else zenoh.Config()
    except Exception as exc:  # zenoh.ZError and OS errors
        raise ConfigError(str(args.config), [("", f"not a Zenoh configuration: {exc}")]) from exc
    settings: list[tuple[str, Any]] = [("mode", args.mode)]
    if args.config:
        settings += _relative_paths(conf, Path(args.config).resolve().parent)
    else:
        settings.append(("scouting/multicast/enabled", False))
    connect = list(args.connect)
    if not connect and not (args.config and json.loads(conf.get_json("connect/endpoints"))):
        # a configuration file's own endpoints stand unless --connect is given
        connect = [] if args.listen or args.mode == "router" else default_endpoints()
    if connect:
        settings.append(("connect/endpoints", connect))
    if args.listen:
        settings.append(("listen/endpoints", list(args.listen)))
    for key, value in settings:
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as exc:
            raise ConfigError("zenoh options", [(key, f"{value!r} refused: {exc}")]) from exc
    return conf


def client_config(endpoint: str, config: str | Path | None = None) -> zenoh.Config:
    """A client's ``zenoh.Config`` for the router at ``endpoint``, as ``--connect endpoint [--config FILE]`` gives it.

    ``config``: a client file (its user, password, certificates); without one, multicast scouting is off.
    """
    args = argparse.Namespace(
        mode="client", connect=[endpoint], listen=[], config=None if config is None else str(config)
    )
    return zenoh_config(args)


def msgpack_encoding() -> zenoh.Encoding:
    """The Zenoh encoding every mrr put and reply carries (:data:`mrr_contract.wire.ENCODING`)."""
    import zenoh  # noqa: PLC0415

    from .wire import ENCODING  # noqa: PLC0415

    return zenoh.Encoding(ENCODING)


def reply_error(query: zenoh.Query, exc: Exception) -> None:
    """Answer ``query`` with Zenoh's error reply, naming ``exc`` (a client then says why, instead of timing out)."""
    query.reply_err(f"{type(exc).__name__}: {exc}".encode(), encoding="text/plain")


def _relative_paths(conf: zenoh.Config, folder: Path) -> list[tuple[str, str]]:
    """Files a configuration names (password dictionary, certificates) relative to its folder, made absolute.

    Zenoh itself would take them from the working directory, so a service started elsewhere
    would not find them.
    """
    from .zenoh_security import PATH_KEYS  # noqa: PLC0415

    out = []
    for key in PATH_KEYS:
        value = json.loads(conf.get_json(key))
        if isinstance(value, str) and value and not Path(value).is_absolute():
            out.append((key, str(folder / value)))
    return out


class RouterUnreachableError(MrrError):
    """No router answered at the configured endpoints within the wait."""


def _endpoints(conf: zenoh.Config) -> list[str]:
    eps = json.loads(conf.get_json("connect/endpoints"))
    return [str(e) for e in eps] if isinstance(eps, list) else []


def _accepting(endpoint: str) -> bool:
    """Whether something accepts TCP connections at a ``tcp/`` or ``tls/`` endpoint (host:port)."""
    m = re.fullmatch(r"(?:tcp|tls)/\[?([^\]]+?)\]?:(\d+)", endpoint.split("#", 1)[0])
    if not m:
        return False
    try:
        with socket.create_connection((m.group(1), int(m.group(2))), timeout=0.5):
            return True
    except OSError:
        return False


# Zenoh's own retry of a client's connection while it waits for a router [ms]: first after 200 ms, then twice as
# long each time up to a second
CONNECT_RETRY = {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}


def open_session(conf: zenoh.Config, wait: float = 15.0, what: str = "mrr") -> zenoh.Session:
    """``zenoh.open(conf)``, waiting up to ``wait`` [s] for a router to listen (a client session needs one at open).

    Services started with or before their router come up once it does, instead of dying at once. The wait is
    Zenoh's own: the client's ``connect/timeout_ms`` and ``connect/retry`` (:data:`CONNECT_RETRY`), unless the
    configuration sets them. A router that accepts the connection but refuses the session (a wrong user,
    password or certificate) is said at once, not after the wait.

    Raises:
        RouterUnreachableError: the message says whether a router listened but refused the session
            (credentials, certificates) or none listened within ``wait``.
    """
    import zenoh  # noqa: PLC0415

    try:
        return zenoh.open(conf)  # a client's default: one attempt
    except zenoh.ZError as exc:
        first = exc
    endpoints = _endpoints(conf)
    listening = [e for e in endpoints if _accepting(e)]
    if listening:
        raise _refused(what, listening, first) from None
    # the wait, set for this open only (the caller's configuration is theirs to open again)
    waiting = {"connect/timeout_ms": {"client": max(0, round(wait * 1000))}, "connect/retry": CONNECT_RETRY}
    unset = [key for key in waiting if json.loads(conf.get_json(key)) is None]
    for key in unset:
        conf.insert_json5(key, json.dumps(waiting[key]))
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        listening = [e for e in endpoints if _accepting(e)]
        if listening:  # a router came up within the wait, and refused the session
            raise _refused(what, listening, exc) from None
        where = f" at {', '.join(endpoints)}" if endpoints else ""
        raise RouterUnreachableError(f"{what}: no Zenoh router reachable{where} within {wait:g} s ({exc})") from None
    finally:
        for key in unset:
            conf.insert_json5(key, "null")


def _refused(what: str, listening: list[str], exc: Exception) -> RouterUnreachableError:
    return RouterUnreachableError(
        f"{what}: the router at {', '.join(listening)} accepts connections but refused this session: "
        f"check the user, password or certificates of --config ({exc})"
    )
