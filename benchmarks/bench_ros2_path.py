"""Benchmark: a ROS 2 robot's JointState to its module's residual, against a bare Zenoh echo of the same messages.

Run: ``./run bench`` (or ``python benchmarks/bench_ros2_path.py [--quick]``). Updates its section of
``docs/benchmarks.md`` (reported, never asserted). On loopback through an embedded router: ``mrr agent --source
ros2`` hosting the two modules of the paper's robot (its file's ``ros2:`` block), and an echo process
that puts every JointState and every command it gets, as they came, on keys of its own. This process publishes,
as a ROS 2 arm at 1 kHz, a JointState and then its command (rmw_zenoh's keys and attachment) and times, for each
state, its put to the arrival of module 1's residual of that sample, to the arrival of its echo, and to the later
of its echo and its command's: the same messages at the same time, so that the ratios are the agent's own cost
(decode, pairing, detector, residual put) over the transport's. The issue's target: the residual's p99 at most
1.5 times the state's echo's (the stricter of the two: the residual cannot come before its command has), over the
states of three runs pooled (a single run's p99 moves by about a quarter from run to run on a 2-core machine).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import msgpack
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
    parse_attachment,
    topic_key,
    write_attachment,
    write_command_array,
    write_joint_state,
)
from mrr_contract.zenoh_session import client_config  # noqa: E402

ECHO_KEY = "bench/ros2_echo"
STATE_KEY = topic_key("/joint_states", JOINT_STATE)
COMMAND_KEY = topic_key("/effort_controller/commands", COMMAND_ARRAY)
ECHO = """
import sys, threading, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", '["%s"]')
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as s:
    state, command = s.declare_publisher("%s/state"), s.declare_publisher("%s/command")
    s.declare_subscriber("%s", lambda m: state.put(m.payload, attachment=m.attachment))
    s.declare_subscriber("%s", lambda m: command.put(m.payload, attachment=m.attachment))
    print("echoing", flush=True)
    threading.Event().wait()
"""


def measure(endpoint: str, seconds: float, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Put JointStates and commands for ``seconds`` at ``rate``; each state's latency [s] to its residual, to its
    echo, and to the later of its echo and its command's (the residual cannot be sooner: it needs both)."""
    sent: dict[int, float] = {}
    residual: dict[int, float] = {}
    echo: dict[int, float] = {}
    command_echo: dict[int, float] = {}
    lock = threading.Lock()

    def on_residual(sample: zenoh.Sample) -> None:
        now = time.perf_counter()
        r = msgpack.unpackb(sample.payload.to_bytes())
        if r["module"] == 1:
            with lock:
                residual[r["seq"]] = now

    def arrival(into: dict[int, float]) -> Callable[[zenoh.Sample], None]:
        def on_echo(sample: zenoh.Sample) -> None:
            now = time.perf_counter()
            assert sample.attachment is not None
            with lock:
                into[parse_attachment(sample.attachment.to_bytes()).sequence_number] = now

        return on_echo

    with zenoh.open(client_config(endpoint)) as session:
        session.declare_subscriber("mrr/paper_two_link/module/1/residual", on_residual)
        session.declare_subscriber(f"{ECHO_KEY}/state", arrival(echo))
        session.declare_subscriber(f"{ECHO_KEY}/command", arrival(command_echo))
        states = session.declare_publisher(STATE_KEY, congestion_control=zenoh.CongestionControl.BLOCK)
        commands = session.declare_publisher(COMMAND_KEY, congestion_control=zenoh.CongestionControl.BLOCK)
        gid = bytes(range(16))
        time.sleep(1.0)
        n = int(seconds * rate)
        start = time.perf_counter()
        for k in range(1, n + 1):
            due = start + k / rate
            while time.perf_counter() < due:
                time.sleep(max(0.0, min(0.0005, due - time.perf_counter())))
            t = 1.0 + k / rate
            now_ns = time.time_ns()
            msg = JointState(t, "", ("shoulder", "elbow"), (0.0, 0.0), (0.1, 0.2), (0.01, 0.02))
            sent[k] = time.perf_counter()
            states.put(write_joint_state(msg), attachment=write_attachment(k, now_ns, gid))
            commands.put(write_command_array([0.1, 0.1]), attachment=write_attachment(k, now_ns, gid))
        time.sleep(1.0)
    with lock:
        both = [k for k in sent if k in residual and k in echo and k in command_echo]
        res = np.array([residual[k] - sent[k] for k in both])
        ech = np.array([echo[k] - sent[k] for k in both])
        pair = np.array([max(echo[k], command_echo[k]) - sent[k] for k in both])
    return res, ech, pair, n


def run_once(seconds: float, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """A router, the agent host and the echo, fresh; :func:`measure` through them."""
    with tempfile.TemporaryDirectory(prefix="mrr-bench-ros2-") as tmp:
        robot = ROOT / "configs" / "robots" / "paper_two_link.yaml"  # its ros2: block: shoulder, elbow
        port = free_port()
        endpoint = f"tcp/127.0.0.1:{port}"
        procs = ProcessGroup(Path(tmp))
        try:
            procs.mrr("router", "router", "--listen", endpoint)
            wait_for_port(port, 15)
            procs.mrr("agents", "agent", "--source", "ros2", "--robot", str(robot), "--connect", endpoint)
            echo = ECHO % (endpoint, ECHO_KEY, ECHO_KEY, STATE_KEY, COMMAND_KEY)
            procs.start("echo", sys.executable, "-c", echo)
            deadline = time.monotonic() + 30
            while "serving" not in (Path(tmp) / "agents.log").read_text() and time.monotonic() < deadline:
                time.sleep(0.2)
            return measure(endpoint, seconds, rate)
        finally:
            procs.stop_all()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one run of 3 s instead of three of 20 s")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    seconds, rate, runs = (3.0, 1000.0, 1) if args.quick else (20.0, 1000.0, 3)
    ms = 1000.0
    rows: list[str] = []
    pooled: list[list[np.ndarray]] = [[], [], []]
    n = 0

    def row(name: str, res: np.ndarray, ech: np.ndarray, pair: np.ndarray) -> tuple[str, float]:
        p50r, p99r, p50e, p99e, p50p, p99p = (
            float(np.percentile(x, q)) * ms for x in (res, ech, pair) for q in (50, 99)
        )
        line = (
            f"| {name} | {p50r:.2f} / {p99r:.2f} | {p50e:.2f} / {p99e:.2f} | {p50p:.2f} / {p99p:.2f} "
            f"| {p99r / p99e:.2f} | {p99r / p99p:.2f} |"
        )
        return line, p99r / p99e

    for run in range(1, runs + 1):
        *timed, n = run_once(seconds, rate)
        for into, x in zip(pooled, timed, strict=True):
            into.append(x)
        rows.append(row(str(run), *timed)[0])
        print(rows[-1], flush=True)
    res, ech, pair = (np.concatenate(x) for x in pooled)
    line, ratio = row(f"all {runs}" if runs > 1 else "all", res, ech, pair)
    rows.append(line)
    lines = header("A ROS 2 robot's JointState to its residual", "bench_ros2_path.py", args.quick)
    lines += [
        f"`mrr agent --source ros2` hosting the paper robot's two modules; in each of {runs} run(s) (a fresh router, "
        f"agent host and echo), {n} JointStates, each followed by its command, put at {rate:g} Hz over "
        f"{seconds:g} s (rmw_zenoh's keys and attachment); {res.size} states timed every way. Latencies from the "
        "JointState's put, p50 / p99 [ms]: to module 1's residual of it; to its bare Zenoh echo (another process "
        "re-puts it); to the later of its echo and its command's echo (the residual needs both).",
        "",
        "| run | residual | state's echo | later of the pair's echoes | residual p99 / state's echo p99 "
        "| residual p99 / pair's echo p99 |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        f"Residual p99 / state's echo p99 over all runs' states: {ratio:.2f} (target at most 1.5: "
        f"{verdict(ratio <= 1.5)}); the single runs' p99 move by about a quarter from run to run on this machine.",
    ]
    publish(args.out, "bench-ros2-path", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
