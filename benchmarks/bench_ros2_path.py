"""Benchmark: a ROS 2 robot's JointState to its module's residual, against a bare Zenoh echo of the same messages.

Run: ``./run bench`` (or ``python benchmarks/bench_ros2_path.py [--quick]``). Updates its section of
``docs/benchmarks.md`` (reported, never asserted). On loopback through an embedded router: ``mrr agent --source
ros2`` hosting the two modules of the paper's robot (a ``ros2:`` block added to its file), and an echo process
that puts every JointState it gets, as it came, on a key of its own. This process publishes, as a ROS 2 arm at
1 kHz, a JointState and then its command (rmw_zenoh's keys and attachment) and times, for each state, its put to
the arrival of module 1's residual of that sample, and its put to the arrival of its echo: the same messages at
the same time, so that the ratio is the agent's own cost (decode, pairing, detector, residual put) over the
transport's. The issue's target: the residual's p99 at most 1.5 times the echo's.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from benchmarks._report import header, publish, verdict  # noqa: E402
from mrr_cli.processes import ProcessGroup, free_port, wait_for_port  # noqa: E402
from mrr_contract.ros2_messages import (  # noqa: E402
    COMMAND_ARRAY,
    JOINT_STATE,
    JointState,
    read_joint_state,
    topic_key,
    write_attachment,
    write_command_array,
    write_joint_state,
)
from mrr_contract.zenoh_session import client_config  # noqa: E402

ROS2_BLOCK = """
ros2:
  commands: {topic: /effort_controller/commands, joints: [shoulder, elbow]}
  joints: {1: shoulder, 2: elbow}
  tau_cmd_side: link
"""
ECHO_KEY = "bench/ros2_echo"
ECHO = """
import sys, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", '["%s"]')
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as s:
    pub = s.declare_publisher("%s")
    s.declare_subscriber("%s", lambda m: pub.put(m.payload))
    print("echoing", flush=True)
    threading.Event().wait()
"""


def measure(endpoint: str, seconds: float, rate: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Put JointStates and commands for ``seconds`` at ``rate``; each state's residual and echo latency [s]."""
    state_key = topic_key("/joint_states", JOINT_STATE)
    sent: dict[float, float] = {}
    residual: dict[float, float] = {}
    echo: dict[float, float] = {}
    lock = threading.Lock()

    def on_residual(sample: zenoh.Sample) -> None:
        import msgpack

        now = time.perf_counter()
        r = msgpack.unpackb(sample.payload.to_bytes())
        if r["module"] == 1:
            with lock:
                residual[round(r["t"], 6)] = now

    def on_echo(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        t = read_joint_state(sample.payload.to_bytes()).stamp
        with lock:
            echo[round(t, 6)] = now

    with zenoh.open(client_config(endpoint)) as session:
        session.declare_subscriber("mrr/paper_two_link/module/1/residual", on_residual)
        session.declare_subscriber(ECHO_KEY, on_echo)
        states = session.declare_publisher(state_key, congestion_control=zenoh.CongestionControl.BLOCK)
        commands = session.declare_publisher(
            topic_key("/effort_controller/commands", COMMAND_ARRAY), congestion_control=zenoh.CongestionControl.BLOCK
        )
        gid = bytes(range(16))
        time.sleep(1.0)
        n = int(seconds * rate)
        start = time.perf_counter()
        for k in range(n):
            due = start + k / rate
            while time.perf_counter() < due:
                time.sleep(max(0.0, min(0.0005, due - time.perf_counter())))
            t = 1.0 + k / rate
            now_ns = time.time_ns()
            msg = JointState(t, "", ("shoulder", "elbow"), (0.0, 0.0), (0.1, 0.2), (0.01, 0.02))
            stamp = round(t, 6)
            sent[stamp] = time.perf_counter()
            states.put(write_joint_state(msg), attachment=write_attachment(k + 1, now_ns, gid))
            commands.put(write_command_array([0.1, 0.1]), attachment=write_attachment(k + 1, now_ns, gid))
        time.sleep(1.0)
    with lock:
        both = [t for t in sent if t in residual and t in echo]
        res = np.array([residual[t] - sent[t] for t in both])
        ech = np.array([echo[t] - sent[t] for t in both])
    return res, ech, n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 s instead of 20 s")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    seconds, rate = (3.0, 1000.0) if args.quick else (20.0, 1000.0)
    with tempfile.TemporaryDirectory(prefix="mrr-bench-ros2-") as tmp:
        robot = Path(tmp) / "two_link_ros2.yaml"
        robot.write_text((ROOT / "configs" / "robots" / "paper_two_link.yaml").read_text() + ROS2_BLOCK)
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        procs = ProcessGroup(Path(tmp))
        try:
            procs.mrr("router", "router", "--listen", endpoint)
            wait_for_port(port, 15)
            procs.mrr("agents", "agent", "--source", "ros2", "--robot", str(robot), "--connect", endpoint)
            state_key = topic_key("/joint_states", JOINT_STATE)
            procs.start("echo", sys.executable, "-c", ECHO % (endpoint, ECHO_KEY, state_key))
            deadline = time.monotonic() + 30
            while "serving" not in (Path(tmp) / "agents.log").read_text() and time.monotonic() < deadline:
                time.sleep(0.2)
            res, ech, n = measure(endpoint, seconds, rate)
        finally:
            procs.stop_all()
    ms = 1000.0
    p50r, p99r = (float(np.percentile(res, q)) * ms for q in (50, 99))
    p50e, p99e = (float(np.percentile(ech, q)) * ms for q in (50, 99))
    ratio = p99r / p99e
    lines = header("A ROS 2 robot's JointState to its residual", "bench_ros2_path.py", args.quick)
    lines += [
        f"`mrr agent --source ros2` hosting the paper robot's two modules; {n} JointStates and as many commands put "
        f"at {rate:g} Hz over {seconds:g} s (rmw_zenoh's keys and attachment), {res.size} of them timed both ways.",
        "",
        "| path | p50 [ms] | p99 [ms] |",
        "|---|---|---|",
        f"| JointState put to module 1's residual | {p50r:.2f} | {p99r:.2f} |",
        f"| JointState put to its bare Zenoh echo (another process re-puts it) | {p50e:.2f} | {p99e:.2f} |",
        "",
        f"Residual p99 / echo p99: {ratio:.2f} (target at most 1.5: {verdict(ratio <= 1.5)}).",
    ]
    publish(args.out, "bench-ros2-path", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
