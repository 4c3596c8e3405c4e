"""Agents and supervisor as separate processes on loopback: discovery, live detection, loss, staleness."""

from __future__ import annotations

import time

import msgpack
import pytest

from mrr_contract.config import load_robot_config
from sim_bus.prescribed import AdditiveFault, PrescribedMotion, synthesize_robot_log
from tests.integration.conftest import module_view, wait_until

pytestmark = pytest.mark.integration

KEY = "mrr/paper_two_link/module/{}/sample"


def present(services, module: int) -> bool:
    v = module_view(services.status(), module)
    return bool(v and v["present"])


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
    # module 1 at t = 6 s (after its t_c of 3.5 s); the agents and the supervisor see it live
    import zenoh

    services.router()
    services.supervisor("--expect", "1,2")
    services.agent(1)
    services.agent(2)
    wait_until(lambda: present(services, 1) and present(services, 2), 20)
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
    assert not v2["fault_latched"]
    faults = [e for e in services.events() if e["kind"] == "fault"]
    assert [e["module"] for e in faults] == [1]
    for p in pubs.values():
        p.undeclare()


def test_a_killed_agent_is_reported_lost_within_a_second_and_found_again(services) -> None:
    services.router()
    services.supervisor("--expect", "1,2")
    services.agent(1)
    services.agent(2)
    wait_until(lambda: present(services, 1) and present(services, 2), 20)
    t0 = time.monotonic()
    services.kill("agent2")
    wait_until(lambda: not present(services, 2), 5, interval=0.05)
    lost_after = time.monotonic() - t0
    assert lost_after < 1.0 + 0.5  # the status query itself takes a few hundred ms here
    assert module_view(services.status(), 2)["level"] == 2  # expected and missing
    services.agent(2)
    wait_until(lambda: present(services, 2), 15)
    kinds = [(e["kind"], e["module"]) for e in services.events()]
    assert ("left", 2) in kinds and kinds.count(("joined", 2)) == 2


def test_stale_when_samples_stop(services) -> None:
    services.router()
    services.supervisor("--expect", "1")
    services.agent(1, "--stale-timeout", "0.5")
    wait_until(lambda: present(services, 1), 20)
    pub = services.session().declare_publisher(KEY.format(1))
    for k in range(300):
        pub.put(msgpack.packb({"t": k * 1e-3, "seq": k, "q": 0.0, "qd": 0.1, "tau_cmd": 0.01, "tau_s": 0.0}))
        time.sleep(0.001)
    v = wait_until(lambda: (v := module_view(services.status(), 1)) and v["level"] == 3 and v, 5)
    assert "no sample" in v["message"]
    # bad payloads are counted by kind, not fatal: the agent still answers its status query
    from mrr_contract.wire import AgentStatus, decode

    pub.put(b"\xc1 not msgpack")
    pub.put(msgpack.packb({"t": 1.0}))
    pub.put(msgpack.packb({"t": 0.5, "seq": 299, "q": 0.0, "qd": 0.1, "tau_cmd": 0.01, "tau_s": 0.0}))  # a duplicate
    time.sleep(0.3)
    session = services.sessions[0]
    replies = [r.ok for r in session.get("mrr/paper_two_link/module/1/status", timeout=3.0) if r.ok is not None]
    status = decode(AgentStatus, replies[0].payload.to_bytes())
    assert status.health.rejected["not_msgpack"] == 1
    assert status.health.rejected["malformed"] == 1
    assert status.health.rejected["duplicate"] == 1
    assert status.health.samples == 300
    assert present(services, 1)
    pub.undeclare()
