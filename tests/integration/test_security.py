"""The secured deployment of configs/zenoh on loopback: authentication, the ACL, the system working under it.

A denied put gives its sender no error (the router drops it), so every denial is checked where
it would have arrived: in the agent's counters, in the supervisor's view and history.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgpack
import pytest

from mrr_cli.processes import free_port
from mrr_contract.client import AgentClient, NoAnswerError, SimClient, SupervisorClient
from mrr_contract.config import default_config_path
from mrr_contract.wire import HealthMsg, ResidualMsg, SupervisorHealth, encode
from tests.helpers import steady_sample
from tests.integration.conftest import module_view, wait_until

pytestmark = pytest.mark.integration

ZDIR = Path(default_config_path("zenoh/router.json5")).parent
B = "mrr/paper_two_link"


def cfg(user: str) -> str:
    return str(ZDIR / f"{user}.json5")


def test_a_secured_router_refuses_sessions_without_the_right_credentials(services, tmp_path) -> None:
    import zenoh

    services.router("--config", cfg("router"))
    with pytest.raises(zenoh.ZError):
        zenoh.open(services.session_config())  # no user, no password
    wrong = tmp_path / "wrong.json5"
    wrong.write_text(
        '{mode: "client", scouting: {multicast: {enabled: false}},'
        ' transport: {auth: {usrpwd: {user: "dashboard", password: "not-its-password"}}}}'
    )
    with pytest.raises(zenoh.ZError):
        zenoh.open(services.session_config(wrong))
    # the same user with its password is let in, and the CLI says what went wrong for the others
    services.session(Path(cfg("dashboard")))
    out = services.cli("status", "--timeout", "1")
    assert out.returncode == 1 and f"the router at {services.endpoint} accepts connections but refused" in out.stderr


def test_the_system_works_under_the_secured_config_and_forged_data_never_arrives(services) -> None:

    services.router("--config", cfg("router"))
    services.client_args = ["--config", cfg("dashboard")]
    services.supervisor("--expect", "1,2", "--config", cfg("supervisor"))
    for m in (1, 2):
        services.agent(m, "--config", cfg(f"agent{m}"))
    services.start("sim", "sim", "--modules", "2", "--connect", services.endpoint, "--config", cfg("bus"))
    dashboard = services.session(Path(cfg("dashboard")))
    operator = services.session(Path(cfg("operator")))

    def agent_health(module: int) -> HealthMsg | None:
        h: HealthMsg | None = services.agent_health(module, via=dashboard)  # a dashboard may ask an agent's status
        return h

    # the system works: both agents take the bus's samples and the dashboard sees them
    wait_until(lambda: (h := agent_health(1)) and h.samples > 500, 30)
    residuals: list[ResidualMsg] = []
    AgentClient(dashboard).residuals(residuals.append)
    wait_until(lambda: all(module_view(services.status(), m) for m in (1, 2)), 20)

    # forgeries, each by an authenticated user without the right: all must be dropped at the router
    sample = {"t": 1.0e6, "seq": 10**9, "q": 0.0, "qd": 0.0, "tau_cmd": 0.0, "tau_s": 0.0}
    forged_health = HealthMsg(
        module=2, level=2, state="fault", message="forged", stamp=time.time(), fault_latched=True, detection_time=1.0
    )
    others = {u: services.session(Path(cfg(u))) for u in ("agent2", "module2", "supervisor")}
    for s in (dashboard, operator, others["agent2"], others["module2"]):
        s.put(f"{B}/module/1/sample", msgpack.packb(sample))  # would make agent 1 refuse every real sample
    for s in (dashboard, operator, others["supervisor"]):
        s.put(f"{B}/module/2/health", encode(forged_health))  # would latch a fault for module 2
    s1 = services.session(Path(cfg("agent1")))
    s1.put(f"{B}/module/2/health", encode(forged_health))  # agent 1 speaking for module 2
    dashboard.liveliness().declare_token(f"{B}/agent/3")  # a module that is not there
    forged_view = SupervisorHealth(robot="paper_two_link", level=0, message="forged", stamp=0.0, modules=[])
    dashboard.declare_queryable(
        f"{B}/supervisor/health", lambda q: q.reply(f"{B}/supervisor/health", encode(forged_view))
    )
    time.sleep(1.0)

    # the operator injects a real fault; it is detected on module 1 only, as without security
    assert SimClient(operator).inject(1, "free_swing", in_=0.5).ok
    v1 = wait_until(lambda: (v := module_view(services.status(), 1)) and v["fault_latched"] and v, 15)
    assert v1["state"] == "fault"

    h1, h2 = agent_health(1), agent_health(2)
    assert h1 is not None and h2 is not None
    assert h1.missed == 0 and sum(h1.rejected.values()) == 0  # no forged sample reached agent 1
    assert h1.last_t is not None and h1.last_t < 1.0e5
    status = services.status()
    assert status is not None
    assert sorted(m["module"] for m in status["modules"]) == [1, 2]  # no forged agent 3
    v2 = module_view(status, 2)
    assert v2 is not None and not v2["fault_latched"] and v2["message"] != "forged"
    kinds = [(e["kind"], e["module"]) for e in services.events()]
    assert ("fault", 1) in kinds and ("fault", 2) not in kinds and ("joined", 3) not in kinds
    # only the real supervisor answers its health query
    answers = SupervisorClient(operator).health_replies(timeout=2.0)
    assert [a.message for a in answers if a.message == "forged"] == [] and len(answers) == 1
    assert residuals and {r.module for r in residuals} == {1, 2}  # readers may read
    assert [st.module for st in AgentClient(dashboard).statuses(timeout=2.0)] == [1, 2]
    # a dashboard may not reset a module (an operator may)
    with pytest.raises(NoAnswerError):
        AgentClient(dashboard).reset(1, timeout=1.0)
    v1 = module_view(services.status(), 1)
    assert v1 is not None and v1["fault_latched"]
    assert AgentClient(operator).reset(1, timeout=2.0).module == 1


ROOT = Path(__file__).resolve().parents[2]


def make_tls_deployment(folder: Path) -> None:
    """scripts/make_certs.sh and mrr secure-config --tls-dir, as docs/security.md says."""
    subprocess.run(
        ["bash", str(ROOT / "scripts" / "make_certs.sh"), str(folder / "certs")], check=True, capture_output=True
    )
    subprocess.run(
        [
            *(sys.executable, "-m", "mrr_cli", "secure-config", "--demo-passwords", "--tls-dir", "certs"),
            *("--endpoint", "tls/127.0.0.1:7447", "--out", str(folder)),
        ],
        check=True,
        capture_output=True,
    )


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make the certificates")
def test_mutual_tls_admits_only_clients_with_a_certificate_of_the_deployments_ca(services, tmp_path) -> None:
    import zenoh

    make_tls_deployment(tmp_path / "deploy")
    make_tls_deployment(tmp_path / "other")  # another CA: its certificates must not be accepted
    services.port = free_port()
    services.endpoint = f"tls/127.0.0.1:{services.port}"
    services.router("--config", str(tmp_path / "deploy" / "router.json5"))
    services.agent(1, "--config", str(tmp_path / "deploy" / "agent1.json5"))
    dashboard = services.session(tmp_path / "deploy" / "dashboard.json5")
    # the module's own publisher, over TLS, reaches its agent
    hw = services.session(tmp_path / "deploy" / "module1.json5")
    pub = hw.declare_publisher(f"{B}/module/1/sample")

    def accepted() -> int:
        h = services.agent_health(1, via=dashboard)
        return h.samples if h is not None else -1

    wait_until(lambda: accepted() == 0, 20)
    for k in range(200):
        pub.put(msgpack.packb(steady_sample(k, qd=0.1, tau_s=0.05)))
    wait_until(lambda: accepted() == 200, 10)
    # the right password but no client certificate, or one of another CA: refused at open
    nocert = tmp_path / "nocert.json5"
    nocert.write_text(
        json.dumps(
            {
                "mode": "client",
                "scouting": {"multicast": {"enabled": False}},
                "transport": {
                    "auth": {"usrpwd": {"user": "dashboard", "password": "dashboard-demo-password"}},
                    "link": {"tls": {"root_ca_certificate": str(tmp_path / "deploy" / "certs" / "ca.pem")}},
                },
            }
        )
    )
    other = json.loads(
        "\n".join(
            line
            for line in (tmp_path / "other" / "dashboard.json5").read_text().splitlines()
            if not line.startswith("//")
        )
    )
    other["transport"]["link"]["tls"]["root_ca_certificate"] = str(tmp_path / "deploy" / "certs" / "ca.pem")
    for key in ("connect_certificate", "connect_private_key"):
        other["transport"]["link"]["tls"][key] = str(tmp_path / "other" / other["transport"]["link"]["tls"][key])
    foreign = tmp_path / "foreign.json5"
    foreign.write_text(json.dumps(other))
    for refused in (nocert, foreign):
        with pytest.raises(zenoh.ZError):
            zenoh.open(services.session_config(refused))


def test_wrong_credentials_are_said_at_once_not_after_the_wait(services, tmp_path) -> None:
    from mrr_contract.zenoh_session import RouterUnreachableError, open_session

    services.router("--config", cfg("router"))
    wrong = tmp_path / "wrong.json5"
    wrong.write_text(
        '{mode: "client", scouting: {multicast: {enabled: false}},'
        ' transport: {auth: {usrpwd: {user: "dashboard", password: "not-its-password"}}}}'
    )
    started = time.monotonic()
    with pytest.raises(RouterUnreachableError, match="accepts connections but refused this session"):
        open_session(services.session_config(wrong), wait=60.0, what="test")
    # a behaviour, not a speed: the 60 s wait is for a router that is not there yet, not for one that said no
    assert time.monotonic() - started < 30.0


def test_a_session_opened_before_its_router_comes_up_within_the_wait(services) -> None:
    from mrr_contract.zenoh_session import open_session

    conf = services.session_config()
    later = threading.Timer(1.5, services.router)
    later.start()
    try:
        session = open_session(conf, wait=20.0, what="test")
    finally:
        later.join()
    try:
        assert session.info.zid() is not None
    finally:
        session.close()
    # the wait was set for that open only: the caller's configuration is as it was
    assert json.loads(conf.get_json("connect/timeout_ms")) is None
