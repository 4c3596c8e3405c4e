"""Agents and supervisor as separate processes on loopback: discovery, live detection, loss, staleness."""

from __future__ import annotations

import re
import time
from typing import Any

import msgpack
import pytest

from mrr_cli.processes import free_port, wait_for_port
from mrr_contract.client import SimClient
from mrr_contract.config import default_config_path, load_robot_config
from sim_bus.prescribed import AdditiveFault, PrescribedMotion, synthesize_robot_log
from tests.helpers import steady_sample
from tests.integration.conftest import module_view, wait_until

pytestmark = pytest.mark.integration

KEY = "mrr/paper_two_link/module/{}/sample"
ROBOT_PLUS = default_config_path("robots/paper_two_link_plus.yaml")
DETECTOR_PLUS = default_config_path("detectors/paper_two_link_plus.yaml")


def present(services, module: int) -> bool:
    v = module_view(services.view(), module)
    return bool(v and v["present"])


def start_two_module_system(services) -> None:
    """Router, supervisor expecting modules 1 and 2, both agents, and both seen by the supervisor."""
    services.router()
    services.supervisor("--expect", "1,2")
    services.agent(1)
    services.agent(2)
    wait_until(lambda: present(services, 1) and present(services, 2), 20)


def test_supervisor_finds_agents_started_before_and_after_it(services) -> None:
    services.router()
    services.agent(1)
    time.sleep(1.0)  # agent 1 is there first: found through the liveliness history
    services.supervisor("--expect", "1,2")
    wait_until(lambda: present(services, 1), 15)
    v2 = module_view(services.status(), 2)
    assert v2 is not None and not v2["present"] and v2["level"] == 2  # expected and missing: ERROR
    services.agent(2)
    wait_until(lambda: present(services, 2), 15)
    kinds = [(e["kind"], e["module"]) for e in services.events()]
    assert ("joined", 1) in kinds and ("joined", 2) in kinds


def test_third_party_samples_with_a_fault_are_detected_on_the_faulty_module(services) -> None:
    # a bare Zenoh session of the test publishes samples per docs/protocol.md: a step fault of 0.1 Nm on
    # module 1 at t = 6 s (after any t_c of the shipped files); the agents and the supervisor see it live
    import zenoh

    start_two_module_system(services)
    log = synthesize_robot_log(
        load_robot_config(),
        PrescribedMotion(duration=8.0, faults=(AdditiveFault(module=1, kind="step", onset=6.0, size=0.1),), seed=3),
    )
    client_session = services.session()
    pubs = {
        m: client_session.declare_publisher(KEY.format(m), congestion_control=zenoh.CongestionControl.BLOCK)
        for m in (1, 2)
    }
    seq = {1: 0, 2: 0}
    for k in range(len(log)):
        m = int(log.module[k])
        payload = {
            "t": float(log.t[k]),
            "seq": seq[m],
            "q": float(log.q[k]),
            "qd": float(log.qd[k]),
            "tau_cmd": float(log.tau_cmd[k]),
            "tau_s": float(log.tau_s[k]),
        }
        pubs[m].put(msgpack.packb(payload))
        seq[m] += 1
        if k % 200 == 0:
            time.sleep(0.002)  # ~10x faster than real time
    v1 = wait_until(lambda: (v := module_view(services.status(), 1)) and v["fault_latched"] and v, 15)
    assert v1["level"] == 2 and v1["state"] == "fault"
    # closed form: -(1/beta) ln(1 - rho beta/(alpha zeta)) ~ 0.12 s after the onset at rho_c = 0.0075
    assert 6.0 < v1["detection_time"] < 6.4
    v2 = module_view(services.status(), 2)
    assert v2 is not None and not v2["fault_latched"]
    faults = [e for e in services.events() if e["kind"] == "fault"]
    assert [e["module"] for e in faults] == [1]
    # the agent's diagnosis, from its module's own samples: a step of 0.1 Nm from 6 s
    d = wait_until(lambda: (v := module_view(services.status(), 1)) and v["diagnosis"], 10)
    assert d["kind"] == "bias" and abs(d["onset"] - 6.0) <= 0.02 and abs(abs(d["zeta"]) - 0.1) <= 0.01
    for p in pubs.values():
        p.undeclare()


def test_the_supervisor_shows_each_faults_diagnosis_and_marks_a_neighbours_flag_consequential(services) -> None:
    # the simulated bus: joint 1 free-swings; 50 ms later a 30 ms jolt on joint 2 (the paper's arm keeps module 2
    # from seeing joint 1's fault through its torque sensor, so the jolt is injected: the demo's stand-in)
    services.router()
    services.supervisor("--expect", "1,2")
    for m in (1, 2):
        services.agent(m, "--robot", str(ROBOT_PLUS), "--detector", str(DETECTOR_PLUS))
    services.start("sim", "sim", "--robot", str(ROBOT_PLUS), "--modules", "2", "--connect", services.endpoint)
    wait_until(lambda: present(services, 1) and present(services, 2), 20)
    robot = ["--robot", str(ROBOT_PLUS)]
    sim = SimClient(services.session(), robot=load_robot_config(ROBOT_PLUS).name)
    # at a set simulated time: the jolt's 30 ms flag module 2 at some phases of the motion and not at others (the
    # bound follows |Y_f|), so a wall-clock onset made the test flaky; the bus's run is the same at the same time
    onset = 8.0
    assert sim.state().t < onset - 1.0, "the bus ran too long before the faults could be scheduled"
    sim.inject(1, "free_swing", at=onset)
    sim.inject(2, "bias", at=onset + 0.05, for_=0.03, size=0.2)

    def diagnosed() -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]] | None:
        status = services.status()
        v1, v2 = module_view(status, 1), module_view(status, 2)
        return (status, v1, v2) if status and v1 and v1["diagnosis"] and v2 and v2["fault_latched"] else None

    status, v1, v2 = wait_until(diagnosed, 30, interval=0.2)
    assert v1["level"] == 2 and v1["consequential_of"] is None
    d = v1["diagnosis"]
    assert d["kind"] == "free_swing" and abs(d["onset"] - onset) <= 0.02  # the bound for step-like faults
    assert v1["message"].startswith(f"free-swinging since {d['onset']:.3f} s, zeta about")
    assert v2["level"] == 1 and v2["consequential_of"] == 1 and v2["message"].startswith("consequential of module 1")
    assert status["level"] == 2
    # what people read: the status table and the event history say the same
    table = services.cli("status", *robot).stdout
    assert "free-swinging since" in table and "consequential of module 1" in table
    events = services.events()
    faults = {e["module"]: e for e in events if e["kind"] == "fault"}
    assert faults[1]["consequential_of"] is None and faults[2]["consequential_of"] == 1
    assert any(e["kind"] == "diagnosis" and e["module"] == 1 and e["diagnosis"]["kind"] == "free_swing" for e in events)


def test_a_killed_agent_is_reported_lost_within_a_second_and_found_again(services) -> None:
    start_two_module_system(services)
    t0 = time.monotonic()
    services.kill("agent2")
    wait_until(lambda: not present(services, 2), 5, interval=0.05)
    lost_after = time.monotonic() - t0
    assert lost_after < 1.0 + 0.5  # within 1 s, plus the query's and a loaded machine's delay
    v2 = module_view(services.status(), 2)
    assert v2 is not None and v2["level"] == 2  # expected and missing
    services.agent(2)
    wait_until(lambda: present(services, 2), 15)
    kinds = [(e["kind"], e["module"]) for e in services.events()]
    assert ("left", 2) in kinds and kinds.count(("joined", 2)) == 2


def test_stale_when_samples_stop(services) -> None:
    services.router()
    services.supervisor("--expect", "1")
    services.agent(1, "--stale-timeout", "0.5")
    wait_until(lambda: present(services, 1), 20)
    import zenoh

    pub = services.session().declare_publisher(KEY.format(1), congestion_control=zenoh.CongestionControl.BLOCK)
    for k in range(300):
        pub.put(msgpack.packb(steady_sample(k, qd=0.1, tau_s=0.0)))
        time.sleep(0.001)
    v = wait_until(lambda: (v := module_view(services.status(), 1)) and v["level"] == 3 and v, 5)
    assert "no sample" in v["message"]
    # bad payloads are counted by kind, not fatal: the agent still answers its status query
    pub.put(b"\xc1 not msgpack")
    pub.put(msgpack.packb({"t": 1.0}))
    pub.put(msgpack.packb({**steady_sample(299, qd=0.1, tau_s=0.0), "t": 0.5}))  # a duplicate

    def agent_status():
        st = services.agent_status(1)
        return st if st and sum(st.health.rejected.values()) >= 3 else None

    status = wait_until(agent_status, 10)
    assert status.health.rejected["not_msgpack"] == 1
    assert status.health.rejected["malformed"] == 1
    assert status.health.rejected["duplicate"] == 1
    assert status.health.samples == 300
    assert present(services, 1)
    pub.undeclare()


def test_hot_plug_and_unplug_through_the_simulated_bus(services) -> None:
    # the simulator runs the paper's two modules; `mrr plug` extends the chain with module 3, whose agent
    # comes up like a module's own; `mrr unplug` shortens it again and the supervisor counts it as removed
    services.router()
    services.supervisor("--expect", "1,2")
    for m in (1, 2):
        services.agent(m, "--robot", str(ROBOT_PLUS))
    services.start("sim", "sim", "--robot", str(ROBOT_PLUS), "--modules", "2", "--connect", services.endpoint)
    wait_until(lambda: present(services, 1) and present(services, 2), 20)
    out = services.cli("plug", "--robot", str(ROBOT_PLUS))
    assert out.returncode == 0 and "mrr plug: module 3 plugged at the tip; the chain is now 1, 2, 3" in out.stdout, (
        out.stdout + out.stderr
    )
    services.agent(3, "--robot", str(ROBOT_PLUS), "--detector", str(DETECTOR_PLUS))
    # the new module's agent boots (a Python process: a second or two here); once its token is up the
    # supervisor lists it, and its samples make it OK
    log = services.tmp / "agent3.log"
    wait_until(lambda: log.exists() and "serving" in log.read_text(), 30)
    t_up = time.monotonic()
    wait_until(lambda: present(services, 3), 5, interval=0.05)
    assert time.monotonic() - t_up < 1.0 + 0.5  # within 1 s, plus the query's and a loaded machine's delay
    wait_until(lambda: (v := module_view(services.view(), 3)) and v["level"] == 0, 20)
    out = services.cli("unplug", "--robot", str(ROBOT_PLUS), "--module", "3")
    assert out.returncode == 0, out.stderr
    t0 = time.monotonic()
    wait_until(lambda: (v := module_view(services.view(), 3)) and v["state"] == "removed", 5, interval=0.05)
    assert time.monotonic() - t0 < 1.0 + 0.5  # within 1 s, plus the query's and a loaded machine's delay
    services.kill("agent3")
    time.sleep(0.5)
    status = services.status()
    assert status["level"] == 0, status  # removed on purpose: no error
    out = services.cli("unplug", "--robot", str(ROBOT_PLUS), "--module", "1")
    assert out.returncode == 2 and "only the distal module" in out.stderr


ROLE_KINDS = ("fault", "primary", "consequential")


# each factor at both its levels, not every combination (CI time): open with an agent per module, and secured with
# modules 1 and 2 hosted (the hot-plugged agent 3 on its own, as its own user: a secured agent per module too)
@pytest.mark.parametrize(
    "secure",
    [[], ["--host-agents", "--secure"]],
    ids=["open", "secured-hosted"],
)
def test_the_demo_runs_every_service_and_stops_them(tmp_path, secure: list[str]) -> None:
    # secured: every service as its own user of configs/zenoh, the hot-plugged agent 3 included (and the host of
    # modules 1 and 2 as the host user)
    # a previous run's history in the same --logs: kept aside, not shown as this run's
    old_run = '{"seq": 1, "stamp": 1.0, "kind": "fault", "module": 2, "detail": "", "detection_time": 1.0}\n'
    (tmp_path / "events.jsonl").write_text(old_run)
    import json
    import subprocess
    import sys

    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "mrr_cli",
            "demo",
            "--duration",
            "12",
            "--fault-at",
            "10",
            "--plug-at",
            "3",
            "--unplug-at",
            "6",
            "--json",
            "--logs",
            str(tmp_path),
            *secure,
        ],
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    result = json.loads(out.stdout)
    modules = {m["module"]: m for m in result["status"]["modules"]}
    assert modules[1]["fault_latched"] and 10.0 < modules[1]["detection_time"] < 10.3
    # the paper's ramp of 1 Nm/s, diagnosed from module 1's own samples; the jolt on joint 2 after it, marked
    d = modules[1]["diagnosis"]
    assert d["kind"] == "ramp" and abs(d["onset"] - 10.0) <= 0.02 and abs(d["parameter"] + 1.0) <= 0.05
    assert modules[1]["consequential_of"] is None and modules[1]["level"] == 2
    assert modules[2]["fault_latched"] and modules[2]["consequential_of"] == 1 and modules[2]["level"] == 1
    assert modules[3]["state"] == "removed"
    kinds = [(e["kind"], e["module"]) for e in result["events"]]
    assert ("joined", 3) in kinds and ("removed", 3) in kinds and ("fault", 1) in kinds
    assert ("diagnosis", 1) in kinds
    # each alarm's role as the history tells it: the fault event's, or a later change's (agents report in any
    # order, so module 2's flag may reach the supervisor before module 1's and be held primary until it does)
    roles = {e["module"]: e["consequential_of"] for e in result["events"] if e["kind"] in ROLE_KINDS}
    assert roles == {1: None, 2: 1}, result["events"]
    assert (tmp_path / "events.previous.jsonl").read_text() == old_run
    # the dashboard ran as the operator beside them; under --json its address goes to stderr
    assert re.search(r"mrr demo: dashboard on http://127\.0\.0\.1:\d+/ \(operator", out.stderr), out.stderr
    assert "dashboard: http://127.0.0.1:" in (tmp_path / "dashboard.log").read_text()
    if "--host-agents" in secure:  # modules 1 and 2 from one process, module 3 from its own
        assert "hosting 2 modules (1-2) on one session" in (tmp_path / "agents.log").read_text()
        assert (tmp_path / "agent3.log").exists() and not (tmp_path / "agent1.log").exists()


def test_a_demo_that_ends_before_the_fault_says_so(tmp_path) -> None:
    import subprocess
    import sys

    argv = ["demo", "--duration", "2", "--plug-at", "9", "--unplug-at", "9", "--no-dashboard", "--logs", str(tmp_path)]
    out = subprocess.run(
        [sys.executable, "-m", "mrr_cli", *argv], capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert (
        "mrr demo: warning: --duration 2 s ends before the fault's onset (--fault-at 29 s): no fault is injected"
        in out.stderr
    )
    assert "dashboard on" not in out.stdout + out.stderr and not (tmp_path / "dashboard.log").exists()


def test_a_restarted_agent_resumes_from_its_checkpoint(services) -> None:
    # after a SIGKILL the agent comes back from its checkpoint: monitoring at once, no new convergence
    # window; another module's agent refuses that checkpoint with a message and exit status 2
    import zenoh

    ckpt = services.tmp / "agent1.ckpt.json"
    services.router()
    # the paper's adaptive scheme: its estimate and its converging-then-monitoring state are what a checkpoint keeps
    paper = ["--detector", str(default_config_path("detectors/paper.yaml"))]
    services.agent(1, "--checkpoint", str(ckpt), "--checkpoint-period", "0.2", *paper)
    wait_until(
        lambda: (services.tmp / "agent1.log").exists() and "serving" in (services.tmp / "agent1.log").read_text(), 30
    )
    session = services.session()
    pub = session.declare_publisher(KEY.format(1), congestion_control=zenoh.CongestionControl.BLOCK)
    for k in range(4000):  # 4 s of samples, past module 1's t_c (0.69 s)
        pub.put(msgpack.packb(steady_sample(k)))

    def status():
        return services.agent_status(1, via=session)

    wait_until(lambda: (s := status()) and s.health.samples == 4000 and s.health.state == "monitoring", 20)
    time.sleep(0.6)  # a checkpoint period or two
    services.kill("agent1")
    services.agent(1, "--checkpoint", str(ckpt), *paper)
    resumed = wait_until(lambda: (s := status()) and s, 30)
    assert resumed.health.state == "monitoring" and resumed.health.samples >= 3000
    log = (services.tmp / "agent1.log").read_text()
    assert "resumed from" in log
    # the same file offered to module 2's agent
    out = services.start("agent2", "agent", "--module", "2", "--checkpoint", str(ckpt), "--connect", services.endpoint)
    assert out.wait(timeout=60) == 2
    assert "is module 1's, this agent serves module 2" in (services.tmp / "agent2.log").read_text()
    pub.undeclare()


def test_a_fault_flagged_while_the_supervisor_is_down_reaches_its_history(services) -> None:
    # the supervisor is SIGKILLed; a fault is flagged meanwhile; the restarted supervisor records it from the
    # agent's latched health with its original detection time, exactly once, and keeps the events from before
    import zenoh

    services.router()
    services.supervisor("--expect", "1")
    services.agent(1)
    wait_until(lambda: present(services, 1), 20)
    services.kill("supervisor")
    session = services.session()
    pub = session.declare_publisher(KEY.format(1), congestion_control=zenoh.CongestionControl.BLOCK)
    for k in range(4200):  # samples the model explains, then a command far from it from t = 4.0 s
        sample = steady_sample(k)
        pub.put(msgpack.packb({**sample, "tau_cmd": 0.5} if k >= 4000 else sample))
    time.sleep(0.5)
    services.supervisor("--expect", "1")
    faults = wait_until(lambda: [e for e in services.events() if e["kind"] == "fault"], 20)
    assert len(faults) == 1 and faults[0]["module"] == 1 and 4.0 <= faults[0]["detection_time"] < 4.2
    kinds = [e["kind"] for e in services.events()]
    assert kinds.count("joined") >= 2  # the first run's events survived the SIGKILL (fsynced)
    # one more restart: the latched fault is not recorded twice
    services.kill("supervisor")
    services.supervisor("--expect", "1")
    wait_until(lambda: present(services, 1), 20)
    time.sleep(1.0)
    assert [e["kind"] for e in services.events()].count("fault") == 1
    pub.undeclare()


def test_services_reconnect_after_the_router_is_killed_and_restarted(services) -> None:
    # the embedded router is SIGKILLed and restarted on the same port: every client session reconnects by
    # itself (about 3 s here), the supervisor's view is right again, and the outage is in the history
    start_two_module_system(services)
    services.kill("router")
    time.sleep(1.0)
    services.router()
    t0 = time.monotonic()
    wait_until(lambda: (s := services.status()) and all(m["present"] for m in s["modules"]), 30, interval=0.2)
    back_after = time.monotonic() - t0
    assert back_after < 15.0
    kinds = [(e["kind"], e["module"]) for e in services.events()]
    assert ("left", 1) in kinds and kinds.count(("joined", 1)) >= 2, kinds


def test_with_two_routers_every_service_fails_over_when_one_is_killed(services) -> None:
    # docs/deployment.md: router B connects to router A; every client lists both endpoints. Agent 1 sits on
    # B only, the rest on A first. A is SIGKILLed and never comes back: the bus, agent 2 and the supervisor
    # must move to B by themselves, or agent 1 would get no samples and agent 2 would not answer through B
    port_b = free_port()
    end_b = f"tcp/127.0.0.1:{port_b}"
    services.router()
    services.start("router_b", "router", "--listen", end_b, "--connect", services.endpoint)
    wait_for_port(port_b, 15)
    both = ("--connect", services.endpoint, "--connect", end_b)
    services.start(
        "supervisor", "supervisor", "--expect", "1,2", "--events-file", str(services.tmp / "ev.jsonl"), *both
    )
    services.start("agent1", "agent", "--module", "1", "--connect", end_b)
    services.start("agent2", "agent", "--module", "2", *both)
    services.start("sim", "sim", "--modules", "2", *both)
    services.endpoint = end_b  # the test's own queries go through B from now on

    def healthy() -> bool:
        s = services.status()
        return bool(s) and [(m["module"], m["present"], m["level"]) for m in s["modules"]] == [
            (1, True, 0),
            (2, True, 0),
        ]

    wait_until(healthy, 30, interval=0.2)
    services.kill("router")
    time.sleep(2.0)
    wait_until(healthy, 20, interval=0.2)
    before = [services.agent_health(m) for m in (1, 2)]
    time.sleep(1.0)
    after = [services.agent_health(m) for m in (1, 2)]
    for b, a in zip(before, after, strict=True):
        assert b is not None and a is not None and a.samples > b.samples + 500  # 1 kHz, through B
    kinds = [(e["kind"], e["module"]) for e in services.events()]
    assert kinds.count(("joined", 2)) >= 2 and ("left", 2) in kinds, kinds  # the outage is in the history
