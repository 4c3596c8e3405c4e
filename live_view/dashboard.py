"""``mrr dashboard``: the robot in a browser, from one Zenoh session and a small HTTP server.

The session subscribes to every module's residuals and to the supervisor's live events, and asks
the supervisor for its aggregated health twice a second (and the simulated bus for its state, for
an operator). :class:`~live_view.dashboard_state.DashboardState` keeps it; each browser gets a
server-sent event stream (``/api/stream``) of what changed, four times a second. The page
(``live_view/static``, uPlot vendored beside it) loads nothing from elsewhere.

Who may do what:

- ``dashboard`` (the default role): sees everything, changes nothing.
- ``operator``: resets a module's latched fault (``POST /api/reset``) and, when a simulator answers,
  injects a fault and plugs or unplugs a module (``/api/inject``, ``/api/plug``, ``/api/unplug``). Under a
  secured Zenoh configuration the role is the session's user: a page can do no more than that user.

Bound to a loopback address it asks for nothing more (and refuses requests whose ``Host`` is not a
loopback name, so another web site cannot reach it through DNS rebinding); on any other address it
serves HTTPS only (a certificate and key given, ``tls``), asks for a token (``?token=`` once, then a
``Secure`` cookie), and refuses to start without TLS: the token and the robot's data would cross the
network in the clear. Actions need a JSON body and the header ``X-MRR-Request``, which a page of
another origin cannot send without this server's consent.
"""

from __future__ import annotations

import hmac
import http.server
import json
import mimetypes
import secrets
import socket
import ssl
import threading
import time
import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from mrr_contract.channels import to_json
from mrr_contract.client import AgentClient, NoAnswerError, RequestRefusedError, SimClient, SupervisorClient
from mrr_contract.kinds import FAULT_KINDS
from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.wire import (
    EventMsg,
    InjectRequest,
    Keys,
    ResidualBatchMsg,
    ResidualMsg,
    SupervisorHealth,
    WireError,
    decode,
    residuals_of,
)
from mrr_contract.zenoh_session import open_session

from .dashboard_state import Cursor, DashboardState
from .hosts import is_loopback, url_host
from .polling import poll_supervisor_health

__all__ = ["ROLES", "Role", "TlsRequiredError", "role_of_config", "run_dashboard", "tls_context"]

Role = Literal["dashboard", "operator"]
ROLES: tuple[Role, ...] = ("dashboard", "operator")

STATIC = Path(__file__).with_name("static")
# every file the page may load, and nothing else (no path from a request reaches the file system)
STATIC_FILES = (
    "index.html",
    "dashboard.js",
    "dashboard.css",
    "vendor/uPlot.iife.min.js",
    "vendor/uPlot.min.css",
    "vendor/uPlot.LICENSE",
)
# the page runs only its own files: no inline script, nothing from another origin
CSP = (
    "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; connect-src 'self'; "
    "frame-ancestors 'none'"  # no other page may frame it (and have its buttons clicked through)
)
MAX_BODY = 4096  # [bytes] an action's JSON body
STREAM_PERIOD = 0.25  # [s] between two updates of a browser's stream
HEALTH_PERIOD = 0.5  # [s] between two questions to the supervisor
SIM_PERIOD = 1.0  # [s] between two questions to the simulator (an operator's only)


def role_of_config(conf: zenoh.Config) -> str | None:
    """The user a Zenoh configuration logs in as (``transport/auth/usrpwd/user``), ``None`` for none."""
    try:
        user = json.loads(conf.get_json("transport/auth/usrpwd/user"))
    except Exception:  # zenoh.ZError: the key is not set
        return None
    return user if isinstance(user, str) and user else None


class ResetAction(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    module: int = Field(ge=1)


class UnplugAction(ResetAction):
    pass


class PlugAction(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class ActionError(Exception):
    """An action refused: ``status`` is the HTTP status, ``str()`` the reason shown on the page."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status = status


class Dashboard:
    """The state, the clients of the services and the actions, shared by the HTTP handlers."""

    def __init__(self, session: zenoh.Session, robot: str, prefix: str, role: Role, window: float) -> None:
        self.keys = Keys(robot, prefix)
        self.robot = robot
        self.role = role
        self.window = window
        self.state = DashboardState(window=window)
        self.lock = threading.Lock()
        self.supervisor = SupervisorClient(session, robot=robot, prefix=prefix, timeout=1.0)
        self.agents = AgentClient(session, robot=robot, prefix=prefix, timeout=2.0)
        self.sim = SimClient(session, robot=robot, prefix=prefix, timeout=1.0)
        self.log = service_logger("dashboard")

    def config(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "role": self.role,
            "window": self.window,
            "fault_kinds": list(FAULT_KINDS),
            "stream_period": STREAM_PERIOD,
        }

    def update(self, cursor: Cursor) -> dict[str, Any]:
        with self.lock:
            return self.state.update(cursor)

    # ---------------------------------------------------------------- what the session hears
    def on_residual(self, sample: zenoh.Sample) -> None:
        """A residual (``module/<id>/residual``) or a batch of them (``module/<id>/residuals``)."""
        key = str(sample.key_expr)
        cls: type[ResidualMsg | ResidualBatchMsg] = ResidualBatchMsg if key.endswith("/residuals") else ResidualMsg
        try:
            msg = decode(cls, sample.payload.to_bytes())
        except WireError:
            with self.lock:
                self.state.count_rejected("residual")
            return
        if self.keys.module_of(key) != msg.module:
            with self.lock:
                self.state.count_rejected("residual")
            return
        with self.lock:
            for r in residuals_of(msg):
                self.state.on_residual(r.module, r.t, r.e, r.threshold, r.tau_f, r.tau_f_hat, r.fault)

    def on_event(self, event: EventMsg) -> None:
        with self.lock:
            self.state.on_events([to_json(event)])

    def poll(self, stop: threading.Event) -> None:
        """Ask the supervisor until ``stop``: its health, and its history when the events need it."""
        poll_supervisor_health(self.supervisor, HEALTH_PERIOD, stop, self._on_health, self._on_silence, self.log)

    def _on_health(self, health: SupervisorHealth) -> None:
        with self.lock:
            self.state.on_health(to_json(health), time.monotonic())
            asked = self.state.needs_history()
        if asked is not None:
            try:
                events = [to_json(e) for e in self.supervisor.events(timeout=2.0)]
            except NoAnswerError:
                return  # asked again at the next answer
            with self.lock:
                self.state.on_history(events, asked)

    def _on_silence(self, reason: str) -> None:
        with self.lock:
            self.state.on_supervisor_silent(reason, time.monotonic())

    def poll_sim(self, stop: threading.Event) -> None:
        """For an operator: the simulated bus's state every second (``None`` while none answers), until ``stop``."""
        while not stop.is_set():
            sim: dict[str, Any] | None = None
            try:
                sim = to_json(self.sim.state())
            except NoAnswerError:
                pass
            except Exception as exc:  # a session error: no simulator for now, asked again
                self.log.warning("asking the simulator: %s: %s", type(exc).__name__, exc)
            with self.lock:
                self.state.on_sim(sim, time.monotonic())
            stop.wait(SIM_PERIOD)

    # ---------------------------------------------------------------- the operator's actions
    def act(self, what: str, body: dict[str, Any]) -> dict[str, Any]:
        """Run action ``what`` with ``body``; the service's answer as JSON.

        Raises:
            ActionError: 403 for a role that may not, 400 for a bad body, 404 for no such action, 409 for a
                request the simulator refused, 502 when nobody answered.
        """
        if what not in ("reset", "inject", "plug", "unplug"):
            raise ActionError(404, f"no action {what!r}")
        if self.role != "operator":
            raise ActionError(403, f"this dashboard runs as the {self.role!r} user, which may not {what}")
        try:
            if what == "reset":
                module = ResetAction.model_validate(body).module
                self.log.info("reset of module %d asked from the page", module)
                return {"health": to_json(self.agents.reset(module))}
            if what == "inject":
                request = InjectRequest.model_validate(body)
                self.log.info("%s fault on module %d asked from the page", request.kind, request.module)
                return to_json(self.sim.inject_request(request))
            if what == "plug":
                PlugAction.model_validate(body)
                self.log.info("plug asked from the page")
                return to_json(self.sim.plug())
            module = UnplugAction.model_validate(body).module
            self.log.info("unplug of module %d asked from the page", module)
            return to_json(self.sim.unplug(module))
        except ValidationError as exc:
            first = exc.errors(include_url=False)[0]
            where = ".".join(str(p) for p in first["loc"]) or "body"
            raise ActionError(400, f"{what}: {where}: {first['msg']}") from None
        except RequestRefusedError as exc:
            raise ActionError(409, f"{what} refused: {exc}") from None
        except NoAnswerError as exc:
            raise ActionError(502, f"{what}: {exc}") from None


def _host_of(header: str) -> str:
    """The host of a ``Host`` header: ``127.0.0.1:8080`` -> ``127.0.0.1``, ``[::1]:8080`` and ``[::1]`` -> ``::1``."""
    if header.startswith("["):
        return header[1 : header.find("]")] if "]" in header else header
    return header.rsplit(":", 1)[0] if header.count(":") == 1 else header


def _handler(
    dash: Dashboard, token: str | None, stop: threading.Event, port: int, https: bool = False
) -> type[http.server.BaseHTTPRequestHandler]:
    log = dash.log
    # a cookie of this port's dashboard: browsers share cookies between the ports of one host
    cookie_name = f"mrr_token_{port}"

    class Handler(http.server.BaseHTTPRequestHandler):
        server_version = "mrr-dashboard"
        protocol_version = "HTTP/1.1"

        def log_message(self, format: str, *args: Any) -> None:
            # the request line without its query: a token in the address stays out of the log
            line = (format % args).replace(self.path, urllib.parse.urlsplit(self.path).path)
            log.debug("%s %s", self.address_string(), line)

        # ------------------------------------------------------------ checks
        def _allowed(self) -> bool:
            """The token (off loopback) and the Host header (on loopback); answers 403 and ``False`` if not."""
            if token is None:
                host = _host_of(self.headers.get("Host") or "")
                if not is_loopback(host):
                    self.close_connection = True
                    self._send_json(403, {"error": f"Host {host!r} is not this machine's loopback"})
                    return False
                return True
            query = urllib.parse.parse_qs(urllib.parse.urlsplit(self.path).query)
            given = query.get("token", [None])[0]
            cookie = self.headers.get("Cookie") or ""
            for part in cookie.split(";"):
                name, _, value = part.strip().partition("=")
                if name == cookie_name and given is None:
                    given = value
            auth = self.headers.get("Authorization") or ""
            if given is None and auth.startswith("Bearer "):
                given = auth[len("Bearer ") :]
            if given is not None and hmac.compare_digest(given.encode(), token.encode()):
                return True
            self.close_connection = True  # what the request still holds (a body) is not read
            self._send_json(401, {"error": "this dashboard asks for its token: open the address it printed"})
            return False

        # ------------------------------------------------------------ answers
        def _send(self, status: int, body: bytes, content_type: str, extra: dict[str, str] | None = None) -> None:
            self.send_response(status)
            self.send_header("Content-Type", content_type)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("Content-Security-Policy", CSP)
            self.send_header("X-Content-Type-Options", "nosniff")
            self.send_header("X-Frame-Options", "DENY")
            for k, v in (extra or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(body)

        def _send_json(self, status: int, obj: Any) -> None:
            self._send(status, json.dumps(obj).encode(), "application/json")

        def do_GET(self) -> None:
            if not self._allowed():
                return
            path = urllib.parse.urlsplit(self.path).path
            if path in ("/", "/index.html"):
                extra = {}
                if token is not None:
                    # Secure over HTTPS: the browser never sends the token over plain HTTP
                    secure = "; Secure" if https else ""
                    extra["Set-Cookie"] = f"{cookie_name}={token}; HttpOnly; SameSite=Strict; Path=/{secure}"
                self._send(200, (STATIC / "index.html").read_bytes(), "text/html; charset=utf-8", extra)
            elif path.startswith("/static/") and path[len("/static/") :] in STATIC_FILES:
                name = path[len("/static/") :]
                kind = mimetypes.guess_type(name)[0] or "text/plain"
                if kind.startswith("text/") or kind.endswith("javascript"):
                    kind += "; charset=utf-8"
                self._send(200, (STATIC / name).read_bytes(), kind)
            elif path == "/api/config":
                self._send_json(200, dash.config())
            elif path == "/api/state":
                self._send_json(200, {"config": dash.config(), **dash.update(Cursor())})
            elif path == "/api/stream":
                self._stream()
            else:
                self._send_json(404, {"error": f"no page {path!r}"})

        def do_POST(self) -> None:
            if not self._allowed():
                return
            path = urllib.parse.urlsplit(self.path).path
            if not path.startswith("/api/"):
                self._send_json(404, {"error": f"no action {path!r}"})
                return
            if self.headers.get("X-MRR-Request") is None:
                self.close_connection = True  # its body is not read
                self._send_json(403, {"error": "an action needs the X-MRR-Request header (the page sends it)"})
                return
            try:
                length = int(self.headers.get("Content-Length") or "0")
            except ValueError:
                length = -1
            if not 0 <= length <= MAX_BODY:
                self.close_connection = True
                self._send_json(400, {"error": f"a body of 0 to {MAX_BODY} bytes is expected"})
                return
            raw = self.rfile.read(length) if length else b"{}"
            try:
                body = json.loads(raw)
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                self._send_json(400, {"error": f"the body is not JSON: {exc}"})
                return
            if not isinstance(body, dict):
                self._send_json(400, {"error": "the body must be a JSON object"})
                return
            try:
                self._send_json(200, {"ok": True, "reply": dash.act(path[len("/api/") :], body)})
            except ActionError as exc:
                self._send_json(exc.status, {"ok": False, "error": str(exc)})
            except Exception as exc:  # a session error on the way: the page is told, the server goes on
                log.error("error handling %s: %s: %s", path, type(exc).__name__, exc)
                self._send_json(500, {"ok": False, "error": f"{type(exc).__name__}: {exc}"})

        def _stream(self) -> None:
            """Server-sent events: ``config`` once, then ``update`` every :data:`STREAM_PERIOD`."""
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            self.close_connection = True
            cursor = Cursor()
            try:
                self.wfile.write(f"event: config\ndata: {json.dumps(dash.config())}\n\n".encode())
                while not stop.is_set():
                    data = json.dumps(dash.update(cursor), allow_nan=False)
                    self.wfile.write(f"event: update\ndata: {data}\n\n".encode())
                    self.wfile.flush()
                    stop.wait(STREAM_PERIOD)
            except (BrokenPipeError, ConnectionResetError):
                return  # the browser went away

    return Handler


class _Server(http.server.ThreadingHTTPServer):
    """The HTTP server; with an SSL context, each connection's TLS handshake on the thread that serves it (not in
    ``accept``, where one slow client would hold up every other)."""

    daemon_threads = True
    tls: ssl.SSLContext | None = None
    HANDSHAKE_TIMEOUT = 10.0  # [s]

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        if self.tls is not None:
            try:
                request.settimeout(self.HANDSHAKE_TIMEOUT)
                request = self.tls.wrap_socket(request, server_side=True)
                request.settimeout(None)
            except (OSError, ssl.SSLError):
                # not TLS, or a handshake that failed: nothing to answer
                self.shutdown_request(request)
                return
        super().process_request_thread(request, client_address)


class _Server6(_Server):
    address_family = socket.AF_INET6


class TlsRequiredError(ValueError):
    """The dashboard asked to listen off loopback without a certificate to serve HTTPS with."""


def tls_context(cert: str | Path, key: str | Path) -> ssl.SSLContext:
    """A server's TLS context from PEM files; ``ValueError`` naming the file that does not load."""
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        ctx.load_cert_chain(str(cert), str(key))
    except FileNotFoundError as exc:
        raise ValueError(f"TLS: no such file {exc.filename or cert}") from None
    except (ssl.SSLError, OSError) as exc:
        raise ValueError(f"TLS: {cert} and {key} are not a PEM certificate and its private key ({exc})") from None
    return ctx


def run_dashboard(
    robot: str,
    zenoh_conf: zenoh.Config,
    host: str = "127.0.0.1",
    port: int = 8080,
    role: Role = "dashboard",
    token: str | None = None,
    prefix: str = "mrr",
    window: float = 10.0,
    stop: threading.Event | None = None,
    announce: Callable[[str], None] = lambda line: print(line, flush=True),
    tls: ssl.SSLContext | None = None,
) -> int:
    """Serve the dashboard until ``stop`` (default: SIGINT/SIGTERM); returns the exit status.

    Args:
        host, port: where the HTTP server listens (port 0: any free one).
        role: ``dashboard`` (sees) or ``operator`` (also resets, injects, plugs and unplugs).
        token: asked of every request; ``None`` on loopback; off loopback a random one if ``None``.
        window: sample time each plot shows [s].
        announce: called once with ``dashboard: http(s)://HOST:PORT/...`` when the server listens.
        tls: serve HTTPS with this context (:func:`tls_context`; required off loopback).

    Raises:
        TlsRequiredError: ``host`` is not loopback and no ``tls`` is given (before anything starts).
        OSError: the server cannot listen on ``host:port``.
    """
    log = service_logger("dashboard")
    keys = Keys(robot, prefix)
    if tls is None and not is_loopback(host):
        raise TlsRequiredError(
            f"{host} is not loopback: off this machine the dashboard serves HTTPS only, or its token and the "
            "robot's data would cross the network in the clear. Give --tls-cert and --tls-key (PEM: your own, or "
            "the router's from `mrr secure-config --tls-dir DIR`), or keep it on loopback and tunnel to it "
            "(ssh -L 8080:127.0.0.1:8080 robot)"
        )
    stop = stop or stop_on_signals()
    if token is None and not is_loopback(host):
        token = secrets.token_urlsafe(18)
    server_class = _Server6 if ":" in host else _Server
    try:
        # bound before the session opens: a port in use is said at once, not after waiting for a router
        server = server_class((host.strip("[]"), port), http.server.BaseHTTPRequestHandler)
    except OSError as exc:
        raise OSError(f"mrr dashboard cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    server.tls = tls
    real_port = int(server.server_address[1])
    scheme = "https" if tls is not None else "http"
    try:
        with open_session(zenoh_conf, what="mrr dashboard") as session:
            dash = Dashboard(session, robot, prefix, role, window)
            server.RequestHandlerClass = _handler(dash, token, stop, real_port, https=tls is not None)
            on_residual = guarded(log, "a residual")(dash.on_residual)
            residuals = [
                session.declare_subscriber(key, on_residual) for key in (keys.residual("*"), keys.residuals("*"))
            ]
            events = dash.supervisor.event_stream(guarded(log, "an event")(dash.on_event))
            pollers = [threading.Thread(target=dash.poll, args=(stop,), name="dashboard-poll", daemon=True)]
            if role == "operator":
                pollers.append(threading.Thread(target=dash.poll_sim, args=(stop,), name="dashboard-sim", daemon=True))
            for poller in pollers:
                poller.start()
            serving = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, daemon=True)
            serving.start()
            url = f"{scheme}://{url_host(host)}:{real_port}/"
            url += f"?token={urllib.parse.quote(token)}" if token else ""
            log.info("serving %s as the %s user for robot %s", url, role, robot)
            announce(f"dashboard: {url} ({role})")
            stop.wait()
            server.shutdown()
            for poller in pollers:
                poller.join(timeout=3.0)
            events.undeclare()
            for sub in residuals:
                sub.undeclare()
    finally:
        server.server_close()
    return 0
