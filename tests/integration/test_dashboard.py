"""``mrr dashboard`` over HTTP with real services: who may see and do what, bad requests, the secured users.

The page itself is driven in a browser by ``test_dashboard_browser.py``; here the server's answers are
checked one by one, as a script (or another site) would meet them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from mrr_cli.processes import free_port, wait_for_port
from mrr_contract.config import default_config_path
from tests.integration.conftest import wait_until

pytestmark = pytest.mark.integration

ZDIR = Path(default_config_path("zenoh/router.json5")).parent
ROOT = Path(__file__).resolve().parents[2]


def cfg(user: str) -> str:
    return str(ZDIR / f"{user}.json5")


def http(
    url: str, body: dict[str, Any] | None = None, headers: dict[str, str] | None = None, raw: bytes | None = None
) -> tuple[int, dict[str, str], Any]:
    """``(status, headers, JSON or text)`` of a GET (or, with a body, a POST)."""
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    request = urllib.request.Request(url, data=data, headers=headers or {}, method="POST" if data else "GET")
    try:
        with urllib.request.urlopen(request, timeout=10) as r:
            status, head, text = r.status, dict(r.headers), r.read().decode()
    except urllib.error.HTTPError as exc:
        status, head, text = exc.code, dict(exc.headers), exc.read().decode()
    try:
        return status, head, json.loads(text)
    except json.JSONDecodeError:
        return status, head, text


ACT = {"Content-Type": "application/json", "X-MRR-Request": "1"}


def dashboard(services, *extra: str) -> str:
    port = free_port()
    services.start(f"dashboard{port}", "dashboard", "--connect", services.endpoint, "--port", str(port), *extra)
    wait_for_port(port, 30)
    return f"http://127.0.0.1:{port}"


def test_the_dashboard_asks_for_its_token_checks_requests_and_lets_the_dashboard_user_change_nothing(services):
    services.router()
    services.supervisor("--expect", "1")
    services.agent(1)
    base = dashboard(services, "--token", "s3cret-token")
    # no token: refused, whatever is asked
    for path in ("/", "/api/state", "/static/dashboard.js"):
        assert http(base + path)[0] == 401, path
    assert http(base + "/?token=wrong")[0] == 401
    # the token in the address once: the page, and a cookie for what it loads next
    status, head, page = http(base + "/?token=s3cret-token")
    assert status == 200 and "<title>mrr-fdi dashboard</title>" in page
    port = base.rsplit(":", 1)[1]
    # named for its port: browsers share a host's cookies between its ports (two dashboards, two tokens)
    assert f"mrr_token_{port}=s3cret-token" in head["Set-Cookie"] and "HttpOnly" in head["Set-Cookie"]
    assert "frame-ancestors 'none'" in head["Content-Security-Policy"] and head["X-Frame-Options"] == "DENY"
    assert "default-src 'self'" in head["Content-Security-Policy"]
    auth = {"Authorization": "Bearer s3cret-token"}
    assert http(base + "/static/dashboard.js", headers={"Cookie": f"mrr_token_{port}=s3cret-token"})[0] == 200
    assert http(base + "/static/dashboard.js", headers={"Cookie": "mrr_token_1=s3cret-token"})[0] == 401
    # the state: the supervisor's view comes within its poll
    state = wait_until(lambda: (s := http(base + "/api/state", headers=auth)[2]) and s.get("health") and s, 20)
    assert state["config"]["role"] == "dashboard" and state["config"]["robot"] == "paper_two_link"
    assert [m["module"] for m in state["health"]["modules"]] == [1]
    # nothing outside the page's own files
    for path in ("/static/../pyproject.toml", "/static/vendor/README.md", "/etc/passwd", "/api/nothing"):
        assert http(base + path, headers=auth)[0] == 404, path
    # an action: refused without the header another site's page cannot send, then for the role
    assert http(base + "/api/reset", {"module": 1}, headers={**auth, "Content-Type": "application/json"})[0] == 403
    status, _, answer = http(base + "/api/reset", {"module": 1}, headers={**auth, **ACT})
    assert status == 403 and answer == {
        "ok": False,
        "error": "this dashboard runs as the 'dashboard' user, which may not reset",
    }
    assert http(base + "/api/reset", raw=b"{not json", headers={**auth, **ACT})[0] == 400
    assert http(base + "/api/reset", raw=b"x" * 5000, headers={**auth, **ACT})[0] == 400


def test_an_operator_resets_and_injects_and_bad_requests_are_named(services):
    services.router()
    services.supervisor("--expect", "1,2")
    for m in (1, 2):
        services.agent(m)
    services.start("sim", "sim", "--connect", services.endpoint, "--modules", "2", "--duration", "40")
    base = dashboard(services, "--role", "operator")
    # on loopback no token; a request whose Host is not loopback is refused (DNS rebinding)
    assert http(base + "/", headers={"Host": "attacker.example"})[0] == 403
    wait_until(lambda: (s := http(base + "/api/state")[2]).get("sim") and s, 30)
    status, _, answer = http(base + "/api/inject", {"module": 1, "kind": "ramp", "in": -1}, headers=ACT)
    assert status == 400 and answer["error"] == "inject: in: Input should be greater than or equal to 0"
    status, _, answer = http(base + "/api/inject", {"module": 7, "kind": "ramp", "in": 0.2}, headers=ACT)
    assert status == 409 and "7 is not plugged" in answer["error"]
    status, _, answer = http(base + "/api/inject", {"module": 1, "kind": "bias", "in": 0.2, "size": 0.3}, headers=ACT)
    assert status == 200 and answer["ok"] and answer["reply"]["fault"]["kind"] == "bias"

    def latched() -> Any:
        s = http(base + "/api/state")[2]
        return s.get("health") and any(m["module"] == 1 and m["fault_latched"] for m in s["health"]["modules"])

    wait_until(latched, 20)
    status, _, answer = http(base + "/api/reset", {"module": 1}, headers=ACT)
    assert status == 200 and answer["reply"]["health"]["module"] == 1
    wait_until(lambda: any(e["kind"] == "reset" and e["module"] == 1 for e in services.events()), 10)
    # the bus refuses what it cannot do, and the page says why
    status, _, answer = http(base + "/api/unplug", {"module": 1}, headers=ACT)
    assert status == 409 and "only the distal module (2)" in answer["error"]
    assert http(base + "/api/unplug", {"module": "2"}, headers=ACT)[0] == 400  # strict: a number


def test_under_the_secured_config_the_page_can_do_no_more_than_its_user(services):
    services.router("--config", cfg("router"))
    services.supervisor("--expect", "1", "--config", cfg("supervisor"))
    services.agent(1, "--config", cfg("agent1"))
    viewer = dashboard(services, "--config", cfg("dashboard"))
    operator = dashboard(services, "--config", cfg("operator"))
    assert http(viewer + "/api/config")[2]["role"] == "dashboard"
    assert http(operator + "/api/config")[2]["role"] == "operator"
    # the dashboard user's file cannot be made an operator's page
    out = subprocess.run(
        [sys.executable, "-m", "mrr_cli", "dashboard", "--config", cfg("dashboard"), "--role", "operator"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert out.returncode == 2 and "logs in as 'dashboard', not 'operator'" in out.stderr

    # both see the supervisor's view through the ACL; only the operator's reset reaches the agent
    def seen(base: str) -> Any:
        return (s := http(base + "/api/state")[2]).get("health") and s

    for base in (viewer, operator):
        wait_until(lambda: seen(base), 30)  # noqa: B023 - called at once, within the iteration
    assert http(viewer + "/api/reset", {"module": 1}, headers=ACT)[0] == 403
    status, _, answer = http(operator + "/api/reset", {"module": 1}, headers=ACT)
    assert status == 200 and answer["reply"]["health"]["module"] == 1


def test_a_port_in_use_is_said_at_once_before_any_router_is_waited_for(tmp_path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        argv = ["dashboard", "--port", str(port), "--connect", "tcp/127.0.0.1:1"]  # no router there either
        out = subprocess.run(
            [sys.executable, "-m", "mrr_cli", *argv], capture_output=True, text=True, timeout=30, check=False
        )
    assert out.returncode == 1
    assert f"mrr dashboard cannot listen on 127.0.0.1:{port}: Address already in use" in out.stderr


def test_off_loopback_the_dashboard_refuses_to_start_without_tls() -> None:
    argv = ["dashboard", "--host", "0.0.0.0", "--port", str(free_port()), "--connect", "tcp/127.0.0.1:1"]
    out = subprocess.run(
        [sys.executable, "-m", "mrr_cli", *argv], capture_output=True, text=True, timeout=30, check=False
    )
    assert out.returncode == 2, out.stderr
    assert "--host 0.0.0.0 is not loopback" in out.stderr and "--tls-cert and --tls-key" in out.stderr
    half = subprocess.run(
        [sys.executable, "-m", "mrr_cli", *argv, "--tls-cert", "x.pem"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert half.returncode == 2 and "--tls-cert and --tls-key go together" in half.stderr


def test_off_loopback_the_dashboard_serves_https_and_a_secure_cookie(services, tmp_path) -> None:
    import ssl
    import urllib.error

    certs = tmp_path / "certs"
    subprocess.run(["bash", str(ROOT / "scripts" / "make_certs.sh"), str(certs)], check=True, capture_output=True)
    services.router()
    port = free_port()
    services.start(
        f"dashboard{port}",
        "dashboard",
        *("--connect", services.endpoint, "--host", "0.0.0.0", "--port", str(port), "--token", "s3cret-token"),
        *("--tls-cert", str(certs / "router.pem"), "--tls-key", str(certs / "router-key.pem")),
    )
    wait_for_port(port, 30)
    trusted = ssl.create_default_context(cafile=str(certs / "ca.pem"))  # the router's certificate names 127.0.0.1
    with urllib.request.urlopen(f"https://127.0.0.1:{port}/?token=s3cret-token", context=trusted, timeout=10) as r:
        assert r.status == 200
        cookie = r.headers["Set-Cookie"]
    assert f"mrr_token_{port}=s3cret-token" in cookie and "; Secure" in cookie and "HttpOnly" in cookie
    # plain HTTP gets no page: the server speaks TLS only
    with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
        urllib.request.urlopen(f"http://127.0.0.1:{port}/?token=s3cret-token", timeout=10).read()
    # and its log says where it serves, with the scheme
    assert wait_until(lambda: f"https://0.0.0.0:{port}/" in services.tail(f"dashboard{port}"), 10)
