"""Two hosts for real (docs/deployment.md, "Two hosts"; docs/reliability.md): a robot host and an operator host.

Network namespaces of their own (tests/integration/hosts.py), a Zenoh router in each, the operator's connecting to
the robot's across a link that delays, drops and cuts. On the robot host the simulator and two agents, its wall
clock 2 s ahead of the operator's all along; on the operator host the supervisor (with its history on disk), the
dashboard and a recorder. One scenario, in order, and a test for each thing it must show:

1. 50 ms each way with 5 % of the packets lost, for a minute, a fault injected and reset inside it;
2. a 30 s partition, a fault flagged on the robot host inside it, then the heal.

It needs root (namespaces, TUN devices) and gcc (the robot's clock); elsewhere it skips, saying why.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from mrr_contract.recording import iter_messages
from tests.integration.conftest import wait_until
from tests.integration.hosts import INTERFACE, Host, TwoHosts, unavailable

pytestmark = pytest.mark.integration

LOCAL = "tcp/127.0.0.1:7447"  # each host's own router, on its own loopback
UPLINK = INTERFACE  # each host's interface to the other
DELAY, LOSS = 0.05, 0.05  # [s] one way; the share of packets lost, each way
LOSSY_FOR = 60.0  # [s]
PARTITION_FOR = 30.0  # [s]
CLOCK_OFFSET = 2.0  # [s]: the robot host's wall clock ahead of the operator's

AGENT_STATUS = """
import json, sys
from mrr_contract.client import AgentClient
with AgentClient.open(endpoint=sys.argv[1], timeout=3.0, wait=10.0) as agents:
    if sys.argv[2] == "reset":
        agents.reset(int(sys.argv[3]))
    s = agents.status(int(sys.argv[3])).health
    print(json.dumps({"latched": s.fault_latched, "detection_time": s.detection_time, "samples": s.samples}))
"""


# the residuals the operator's side receives for a while, and how far their sample time advanced: a stream that
# keeps up advances its sample time by the wall time passed and loses none
STREAM = """
import json, sys, time, threading
import msgpack, zenoh
from mrr_contract.wire import Keys
from mrr_contract.zenoh_session import client_config
got, lock = {}, threading.Lock()
def on(s):
    r = msgpack.unpackb(s.payload.to_bytes())
    with lock:
        m = got.setdefault(r["module"], {"n": 0, "gaps": 0, "t0": r["t"], "seq": r["seq"] - 1})
        m["n"] += 1
        m["gaps"] += max(0, r["seq"] - m["seq"] - 1)
        m["seq"], m["t1"] = r["seq"], r["t"]
with zenoh.open(client_config(sys.argv[1])) as session:
    sub = session.declare_subscriber(Keys(sys.argv[2]).residual("*"), on)
    time.sleep(float(sys.argv[3]))
with lock:
    print(json.dumps({m: [v["n"], v["gaps"], v.get("t1", v["t0"]) - v["t0"]] for m, v in got.items()}))
"""
STEADY_FOR = 2.0  # [s]


def _why_not() -> str | None:
    if sys.platform != "linux":
        return "network namespaces are Linux's"
    return unavailable(clock_offset=True)


def status(host: Host) -> dict[str, Any] | None:
    out = host.cli("status", "--json", "--timeout", "3", "--connect", LOCAL)
    return json.loads(out.stdout) if out.returncode == 0 else None


def levels(host: Host) -> dict[int, tuple[bool, int]]:
    s = status(host)
    return {m["module"]: (m["present"], m["level"]) for m in s["modules"]} if s else {}


def agent(host: Host, *args: str) -> dict[str, Any]:
    out = host.run(sys.executable, "-c", AGENT_STATUS, LOCAL, *args)
    assert out.returncode == 0, out.stderr
    got: dict[str, Any] = json.loads(out.stdout)
    return got


def steady(host: Host) -> dict[str, Any] | None:
    """Module 1's and 2's residuals for STEADY_FOR seconds on ``host``, when the stream kept up (each module's
    sample time advanced by the wall time, give or take 20 %, none lost); ``None`` when it did not."""
    out = host.run(sys.executable, "-c", STREAM, LOCAL, "paper_two_link", str(STEADY_FOR))
    if out.returncode != 0:
        return None
    seen = json.loads(out.stdout)
    ok = set(seen) == {"1", "2"} and all(
        gaps == 0 and abs(advanced - STEADY_FOR) <= 0.2 * STEADY_FOR for _n, gaps, advanced in seen.values()
    )
    return seen if ok else None


def events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    why = _why_not()
    if why is not None:
        pytest.skip(why)
    logs = tmp_path_factory.mktemp("two_hosts")
    hosts = TwoHosts(logs, robot_clock_offset=CLOCK_OFFSET, seed=7)
    robot, op = hosts.robot, hosts.operator
    history = logs / "events.jsonl"
    seen: dict[str, Any] = {"logs": logs, "history": history, "hosts": hosts}
    try:
        # each router's link to the other host through UPLINK: puts dropped there rather than held up when it is cut
        robot.mrr("robot_router", "router", "--listen", "tcp/0.0.0.0:7447", "--uplink", UPLINK)
        op.mrr("op_router", "router", "--listen", LOCAL, "--connect", f"tcp/{robot.address}:7447", "--uplink", UPLINK)
        robot.mrr("sim", "sim", "--modules", "2", "--connect", LOCAL)
        for m in (1, 2):
            robot.mrr(f"agent{m}", "agent", "--module", str(m), "--connect", LOCAL)
        # a report delayed by TCP's retransmission under loss is late, not missing: 2 s (docs/deployment.md)
        op.mrr(
            "supervisor",
            "supervisor",
            *("--expect", "1,2", "--events-file", str(history), "--stale-timeout", "2", "--connect", LOCAL),
        )
        op.mrr("recorder", "record", "--out", str(logs / "operator.mcap"), "--connect", LOCAL)
        op.mrr("dashboard", "dashboard", "--port", "8080", "--connect", LOCAL)
        wait_until(lambda: levels(op) == {1: (True, 0), 2: (True, 0)}, 60, interval=1.0)
        # the link's delay from here on, as a WAN's is (its TCP settled to the 100 ms round trip before the loss
        # begins: a delay jumping from 0 to 50 ms at the loss's onset made a burst of drops under load), and the
        # stream across it in its steady state: on a busy machine the robot host's processes start behind and
        # catch up in a burst, which a lossy link would then be blamed for (the uplink drops what it cannot carry,
        # by design)
        link = hosts.link
        link.delay = DELAY
        seen["steady"] = wait_until(lambda: steady(op), 90, interval=0.5)

        # 1. delay and loss for a minute, a fault injected and reset from the operator's side inside it
        seen["lossy_from"] = time.time()
        link.loss = LOSS
        time.sleep(LOSSY_FOR / 3)
        out = op.cli("inject", "--module", "1", "--kind", "bias", "--size", "0.5", "--for", "1", "--connect", LOCAL)
        assert out.returncode == 0, out.stderr
        first = wait_until(lambda: [e for e in events(history) if e["kind"] == "fault" and e["module"] == 1], 20)
        seen["lossy_fault"], seen["lossy_fault_seen"] = first[0], time.time()
        before = time.time()
        clock = robot.run(sys.executable, "-c", "import time; print(time.time())")
        seen["robot_clock"] = (before, float(clock.stdout), time.time())
        time.sleep(3.0)  # its fault ended (1 s), its diagnosis in
        seen["lossy_reset"] = agent(op, "reset", "1")
        agent(op, "reset", "2")  # a flag its neighbour's jolt may have raised (the coupling's, not the network's)
        time.sleep(max(0.0, seen["lossy_from"] + LOSSY_FOR - time.time()))
        seen["lossy_levels"] = levels(op)
        seen["lossy_to"] = time.time()
        seen["lossy_link"] = (link.forwarded, link.lost)
        link.delay, link.loss = 0.0, 0.0

        # 2. a partition: the agents go on detecting, the operator sees them STALE; a fault flagged inside it
        time.sleep(3.0)
        seen["partition_from"] = time.time()
        link.partitioned = True
        # the robot's own traffic goes on: its agents' samples counted across the first seconds of the cut, when a
        # router without --uplink held every link up (Zenoh's block/wait_before_close, 5 s)
        first_count, t_first = agent(robot, "status", "1")["samples"], time.monotonic()
        time.sleep(max(0.0, seen["partition_from"] + 4.0 - time.time()))
        seen["cut_sample_rate"] = (agent(robot, "status", "1")["samples"] - first_count) / (time.monotonic() - t_first)
        time.sleep(max(0.0, seen["partition_from"] + 5.0 - time.time()))
        out = robot.cli("inject", "--module", "2", "--kind", "bias", "--size", "0.5", "--connect", LOCAL)
        assert out.returncode == 0, out.stderr
        seen["robot_side"] = wait_until(lambda: (a := agent(robot, "status", "2"))["latched"] and a, 15)
        time.sleep(max(0.0, seen["partition_from"] + PARTITION_FOR / 2 - time.time()))
        seen["partition_levels"] = levels(op)
        time.sleep(max(0.0, seen["partition_from"] + PARTITION_FOR - time.time()))
        link.partitioned = False
        seen["healed"] = time.time()
        seen["partition_cut"] = link.cut
        # module 2's fault of the partition (not a flag its neighbour's jolt may have raised in the lossy minute)
        seen["after_fault"] = wait_until(
            lambda: [
                e
                for e in events(history)
                if e["kind"] == "fault" and e["module"] == 2 and e["stamp"] >= seen["partition_from"]
            ],
            60,
            interval=0.5,
        )
        wait_until(lambda: levels(op).get(1) == (True, 0), 60, interval=1.0)
        seen["healed_levels"] = levels(op)
        seen["exited"] = hosts.group.exited()
        hosts.group.stop("recorder")  # SIGTERM: the file finished, its summary said
        seen["recorder_log"] = (logs / "recorder.log").read_text(errors="replace")
        yield seen
    finally:
        hosts.close()


def test_delay_and_loss_lose_no_event_and_make_no_module_stale(scenario: dict[str, Any]) -> None:
    forwarded, lost = scenario["lossy_link"]
    assert lost > 0.02 * (forwarded + lost), (forwarded, lost)  # the link did drop about 5 %
    window = [e for e in events(scenario["history"]) if scenario["lossy_from"] <= e["stamp"] <= scenario["lossy_to"]]
    assert not [e for e in window if e["kind"] in ("stale", "left")], window
    kinds = [(e["kind"], e["module"]) for e in window]
    assert ("fault", 1) in kinds and ("reset", 1) in kinds, kinds
    assert scenario["lossy_levels"] == {1: (True, 0), 2: (True, 0)}
    assert not scenario["lossy_reset"]["latched"]


def test_a_partition_shows_stale_and_its_fault_arrives_once_after_the_heal(scenario: dict[str, Any]) -> None:
    # during it: the robot's modules STALE or gone on the operator's side, while agent 2 latched its fault
    assert all(level == 3 or not present for present, level in scenario["partition_levels"].values()), scenario[
        "partition_levels"
    ]
    # the robot's agents went on receiving their samples at about 1 kHz from the first second of the cut (each count
    # asked by a process that takes a while to start: the rate is over the seconds between the two answers)
    assert scenario["cut_sample_rate"] > 700, scenario["cut_sample_rate"]
    robot_side = scenario["robot_side"]
    assert robot_side["latched"] and robot_side["detection_time"] is not None
    # after: that fault in the history once, with its agent's detection time, recorded after the heal
    faults = scenario["after_fault"]
    assert len(faults) == 1 and faults[0]["detection_time"] == robot_side["detection_time"]
    assert faults[0]["stamp"] >= scenario["healed"] - 0.5
    history = events(scenario["history"])
    assert [e["seq"] for e in history] == list(range(1, len(history) + 1))  # no gap
    during = [e for e in history if scenario["partition_from"] <= e["stamp"] <= scenario["healed"]]
    assert {(e["kind"], e["module"]) for e in during} >= {("stale", 1), ("stale", 2)} or {
        ("left", 1),
        ("left", 2),
    } <= {(e["kind"], e["module"]) for e in during}, during
    assert scenario["healed_levels"][1] == (True, 0)


def test_residuals_lost_across_the_link_are_counted_and_said(scenario: dict[str, Any]) -> None:
    line = [x for x in scenario["recorder_log"].splitlines() if "missing by seq" in x]
    assert line, scenario["recorder_log"][-2000:]
    said = dict(
        (part.rsplit(" ", 1)[0], int(part.rsplit(" ", 1)[1]))
        for part in line[-1].split("missing by seq (never received): ", 1)[1].split(", ")
    )
    # counted again from the file itself, and apart for the lossy minute (received then: by the recorder's clock)
    last: dict[str, int] = {}
    gaps: dict[str, int] = {}
    lossy: dict[str, list[int]] = {}  # topic -> [received, missing] inside the lossy minute
    window = (scenario["lossy_from"] + 1.0, scenario["lossy_to"])
    for m in iter_messages(scenario["logs"] / "operator.mcap"):
        if m.topic.endswith("/residual"):
            seq = int(m.json()["seq"])
            missing = seq - last[m.topic] - 1 if m.topic in last and seq > last[m.topic] + 1 else 0
            gaps[m.topic] = gaps.get(m.topic, 0) + missing
            if window[0] <= m.log_time / 1e9 <= window[1]:
                counts = lossy.setdefault(m.topic, [0, 0])
                counts[0] += 1
                counts[1] += missing
            last[m.topic] = max(seq, last.get(m.topic, seq))
    for topic in ("/module/1/residual", "/module/2/residual"):
        assert said[topic] == gaps.get(topic, 0)
        # the lossy minute itself: TCP resent what the link dropped, and the residuals kept up (under 1 % missing)
        received, missing = lossy[topic]
        assert received > 40_000 and missing < 0.01 * (received + missing), (topic, received, missing)
    # the partition cut 30 s of them: at 1 kHz, at least 20 000 a module never reached the operator
    assert said["/module/2/residual"] > 20_000


def test_a_robot_clock_2_s_ahead_breaks_nothing(scenario: dict[str, Any]) -> None:
    # the robot host's clock was ahead: a robot process read it between the test's two readings, plus the offset
    before, robot_time, after = scenario["robot_clock"]
    assert before + CLOCK_OFFSET - 0.05 <= robot_time <= after + CLOCK_OFFSET + 0.05, scenario["robot_clock"]
    # every process is still running, and the operator's history is stamped by the operator's clock: the fault's
    # event bears a time before the test saw it, not 2 s after
    assert scenario["exited"] == []
    assert scenario["lossy_fault"]["stamp"] <= scenario["lossy_fault_seen"] + 0.2
    assert scenario["lossy_levels"] == {1: (True, 0), 2: (True, 0)}  # staleness judged on its own receive times
