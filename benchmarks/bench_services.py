"""Benchmarks of the distributed services (not a test: targets are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_services.py [--quick]``). Updates its
section of ``docs/benchmarks.md``. Everything runs as separate processes on loopback
through an embedded router:

- latency from a sample's publication to its residual's receipt, through one agent
  process (bench -> router -> agent -> router -> bench), at 1 kHz, p50 / p99; beside a
  bare Zenoh echo process over the same path in the same run;
- latency from the publication of the sample that trips a fault to the receipt of the
  supervisor's ``fault`` event (bench -> agent -> supervisor -> bench), p50 / p99 over
  repeated trips;
- samples lost over a run at 1 kHz, and the CPU an agent uses;
- modules served at 1 kHz each with no sample lost (8, 16, 32 agents, one process each; 8, 16, 32, 64 in one
  host process, ``mrr agent --module 1-N``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict  # noqa: E402
from mrr_cli.processes import ProcessGroup, free_port  # noqa: E402
from mrr_contract.client import AgentClient  # noqa: E402
from mrr_contract.wire import Keys, SampleMsg, encode  # noqa: E402
from mrr_contract.zenoh_session import client_config, msgpack_encoding  # noqa: E402

KEYS = Keys("paper_two_link")
SCALE_KEYS = Keys("scale_chain")
ECHO = """
import sys, zenoh, json, threading
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
with zenoh.open(conf) as s:
    pub = s.declare_publisher("bench/pong")
    sub = s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload.to_bytes()))
    threading.Event().wait()
"""


PAPER_DETECTOR = ROOT / "configs" / "detectors" / "paper.yaml"


def session(endpoint: str) -> Any:
    import zenoh

    return zenoh.open(client_config(endpoint))


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def sample(k: int, tau_cmd: float = 0.01) -> bytes:
    qd = 0.3 + 0.2 * float(np.sin(k * 1e-3))
    return encode(SampleMsg(t=k * 1e-3, seq=k, q=0.0, qd=qd, tau_cmd=tau_cmd, tau_s=0.1))


def paced(n: int, rate: float, send: Any) -> None:
    """Call ``send(k)`` n times at ``rate`` per second (deadline-paced)."""
    start = time.perf_counter()
    for k in range(n):
        send(k)
        delay = start + (k + 1) / rate - time.perf_counter()
        if delay > 0:
            time.sleep(delay)


def sample_publishers(s: Any, keys: Keys, modules: int) -> list[Any]:
    """A publisher of each module's samples, 1 .. ``modules``, as `mrr sim` declares them: congestion control BLOCK
    (a slow receiver holds the publisher back, which the runs report, rather than the router dropping samples)."""
    import zenoh

    block = zenoh.CongestionControl.BLOCK
    return [
        s.declare_publisher(keys.sample(m), encoding=msgpack_encoding(), congestion_control=block)
        for m in range(1, modules + 1)
    ]


def publish_paced(
    pubs: list[Any], payload: Any, sent: NDArray[Any], rate: float = 1000.0, clock: Any = time.perf_counter_ns
) -> float:
    """Sample ``k`` (``payload(k)``) to every publisher, for each ``k`` of ``sent`` at ``rate`` per second
    (:func:`paced`), ``sent[k]`` the ``clock()`` when it went; when the first went [``time.perf_counter``, s]."""

    def send(k: int) -> None:
        message = payload(k)
        sent[k] = clock()
        for p in pubs:
            p.put(message)

    start = time.perf_counter()
    paced(len(sent), rate, send)
    return start


def latency_run(endpoint: str, procs: ProcessGroup, seconds: float) -> dict[str, Any]:
    """Sample-to-residual through agent 1, and a bare echo over the same path, interleaved in one run."""
    agent = procs.mrr("agent1", "agent", "--module", "1", "--connect", endpoint, "--detector", str(PAPER_DETECTOR))
    procs.start("echo", sys.executable, "-c", ECHO, endpoint)
    s = session(endpoint)
    try:
        sent: dict[int, int] = {}
        got: dict[int, int] = {}
        echo_sent: dict[int, int] = {}
        echo_got: dict[int, int] = {}

        def on_res(smp: Any) -> None:
            seq = msgpack.unpackb(smp.payload.to_bytes())["seq"]
            got[seq] = time.perf_counter_ns()

        def on_pong(smp: Any) -> None:
            echo_got[int(smp.payload.to_bytes())] = time.perf_counter_ns()

        # raw subscribers: the receive time is taken before decoding (msgpack only, the seq), as a bare echo's is
        sub = s.declare_subscriber(KEYS.residual(1), on_res)
        sub2 = s.declare_subscriber("bench/pong", on_pong)
        pub = s.declare_publisher(KEYS.sample(1), encoding=msgpack_encoding())
        ping = s.declare_publisher("bench/ping")
        time.sleep(3.0)  # both processes up and connected
        n = int(seconds * 1000)
        cpu0, wall0 = cpu_seconds(agent.pid), time.perf_counter()

        def send(k: int) -> None:
            sent[k] = time.perf_counter_ns()
            pub.put(sample(k))
            echo_sent[k] = time.perf_counter_ns()
            ping.put(str(k).encode())

        paced(n, 1000.0, send)
        time.sleep(1.0)
        cpu = (cpu_seconds(agent.pid) - cpu0) / (time.perf_counter() - wall0)
        lat = np.array([(got[k] - sent[k]) / 1e3 for k in sent if k in got])
        echo = np.array([(echo_got[k] - echo_sent[k]) / 1e3 for k in echo_sent if k in echo_got])
        for e in (sub, sub2, pub, ping):
            e.undeclare()
    finally:
        s.close()
    return {
        "samples": n,
        "lost": n - lat.size,
        "res_p50": float(np.percentile(lat, 50)),
        "res_p99": float(np.percentile(lat, 99)),
        "echo_p50": float(np.percentile(echo, 50)),
        "echo_p99": float(np.percentile(echo, 99)),
        "echo_lost": n - echo.size,
        "cpu": cpu,
    }


def fault_run(endpoint: str, procs: ProcessGroup, trips: int, events_file: Path | None = None) -> dict[str, Any]:
    """Time from the tripping sample's publication to the supervisor's fault event, over repeated trips; and where
    it goes: the first flagged residual and the first health report with the latch as the bench receives them
    (each a hop through the router, as the event is), the supervisor's events written to ``events_file``."""
    extra = ["--events-file", str(events_file)] if events_file is not None else []
    procs.mrr("supervisor", "supervisor", "--connect", endpoint, "--expect", "2", *extra)
    # the paper's adaptive scheme, as these figures were first measured: its t_c lets the hand-made samples
    # below pass as normal (the shipped default, eq (31) from the first sample, would flag them at once)
    procs.mrr("agent2", "agent", "--module", "2", "--connect", endpoint, "--detector", str(PAPER_DETECTOR))
    s = session(endpoint)
    stages: dict[str, list[float]] = {"flag": [], "health": [], "event": []}
    try:
        arrived = threading.Event()
        t_at: dict[str, int] = {}

        def first(stage: str) -> None:
            if stage not in t_at:
                t_at[stage] = time.perf_counter_ns()

        def on_event(smp: Any) -> None:
            if msgpack.unpackb(smp.payload.to_bytes())["kind"] == "fault":
                first("event")
                arrived.set()

        def on_residual(smp: Any) -> None:
            if msgpack.unpackb(smp.payload.to_bytes())["fault"]:
                first("flag")

        def on_health(smp: Any) -> None:
            if msgpack.unpackb(smp.payload.to_bytes()).get("fault_latched"):
                first("health")

        subs = [
            s.declare_subscriber(KEYS.supervisor_event, on_event),
            s.declare_subscriber(KEYS.residual(2), on_residual),
            s.declare_subscriber(KEYS.health(2), on_health),
        ]
        pub = s.declare_publisher(KEYS.sample(2), encoding=msgpack_encoding())
        time.sleep(3.0)
        k = 0
        for _ in range(trips):
            # normal samples past t_c (7.8 s for module 2 in paper.yaml, fed faster than real time), then one far off
            for _ in range(23_000):
                pub.put(sample(k))
                k += 1
            time.sleep(0.5)
            AgentClient(s).reset(2)  # clear any latch from the last trip
            time.sleep(0.3)
            arrived.clear()
            t_at.clear()
            t0 = time.perf_counter_ns()
            for _ in range(40):  # e rises through the filter: a strong step trips within a few samples
                pub.put(sample(k, tau_cmd=5.0))
                k += 1
            if arrived.wait(5.0) and all(x in t_at for x in stages):
                for stage, lat in stages.items():
                    lat.append((t_at[stage] - t0) / 1e3)
        for e in subs:
            e.undeclare()
        pub.undeclare()
    finally:
        s.close()
    out: dict[str, Any] = {"trips": len(stages["event"]), "events_file": events_file is not None}
    for stage, lat in stages.items():
        out[f"{stage}_p50"] = float(np.percentile(lat, 50))
        out[f"{stage}_p99"] = float(np.percentile(lat, 99))
    # the supervisor's own hop, trip by trip: the health report with the latch in, its fault event out (decode,
    # rules, the history on disk, publish, and the router between)
    hop = [e - h for e, h in zip(stages["event"], stages["health"], strict=True)]
    out["hop_p50"], out["hop_p99"] = float(np.percentile(hop, 50)), float(np.percentile(hop, 99))
    out["p50"], out["p99"] = out["event_p50"], out["event_p99"]
    return out


HOST_ECHO = """
import sys, zenoh, json, threading
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
with zenoh.open(conf) as s:
    pubs = {}
    def echo(smp):
        m = str(smp.key_expr).split("/")[3]
        pub = pubs.get(m) or pubs.setdefault(m, s.declare_publisher("bench/pong/" + m))
        pub.put(smp.payload.to_bytes())
    sub = s.declare_subscriber(sys.argv[2], echo)
    threading.Event().wait()
"""


def scale_run(
    endpoint: str,
    procs: ProcessGroup,
    modules: int,
    seconds: float,
    hosted: bool = False,
    residual_every: int = 1,
    echo: bool = False,
) -> dict[str, Any]:
    """``modules`` agents, each fed at 1 kHz for ``seconds``: residuals received against those due, and latency.

    ``hosted``: all in one process (``mrr agent --module 1-N``), else one process each. ``echo``: no agents but a
    bare Zenoh process that re-publishes every sample (one subscription, as a host's), for the same aggregate rate.
    Latency is from the publication of the sample that completes a residual's window (with ``residual_every``
    N, the N-th; its peak may be an earlier sample) to the residual's receipt.
    """
    # a threshold the hand-made samples stay under: with the calibrated one every module would latch a fault at
    # once, and 64 diagnoses at a time (0.1-0.3 s of CPU each, rechecked for 10 s) are not the steady load measured
    common = ["--robot", str(ROBOT_N), "--detector", str(DETECTOR_QUIET), "--connect", endpoint]
    names: list[str] = []
    if echo:
        names = ["scale-echo"]
        agents = [procs.start("scale-echo", sys.executable, "-c", HOST_ECHO, endpoint, SCALE_KEYS.sample("*"))]
    elif hosted:
        names = ["scale-host"]
        every = ["--residual-every", str(residual_every)]
        agents = [procs.mrr("scale-host", "agent", "--module", f"1-{modules}", *common, *every)]
    else:
        names = [f"scale{m}" for m in range(1, modules + 1)]
        agents = [procs.mrr(f"scale{m}", "agent", "--module", str(m), *common) for m in range(1, modules + 1)]
    s = session(endpoint)
    try:
        received: list[tuple[int, int]] = []  # (seq, receipt time [ns])
        record = received.append

        def on_res(smp: Any) -> None:
            now = time.perf_counter_ns()
            record((msgpack.unpackb(smp.payload.to_bytes())["seq"], now))

        sub = s.declare_subscriber("bench/pong/*" if echo else SCALE_KEYS.residual("*"), on_res)
        pubs = sample_publishers(s, SCALE_KEYS, modules)
        time.sleep(3.0 + 0.2 * modules)
        n = int(seconds * 1000)
        sent = np.zeros(n, dtype=np.int64)
        router = procs.procs["router"].pid
        cpu0, router0 = sum(cpu_seconds(a.pid) for a in agents), cpu_seconds(router)
        w0 = publish_paced(pubs, sample, sent)
        behind = time.perf_counter() - w0 - seconds
        time.sleep(1.5)
        wall = time.perf_counter() - w0
        cpu = (sum(cpu_seconds(a.pid) for a in agents) - cpu0) / wall / modules
        router_cpu = (cpu_seconds(router) - router0) / wall
        sub.undeclare()
        for p in pubs:
            p.undeclare()
    finally:
        s.close()
    procs.stop_many(names)
    window = 1 if echo else residual_every
    due = modules * (n // window)  # one residual per window of `every` samples (no flag changes here)
    seqs = np.array([q for q, _ in received], dtype=np.int64)
    got = np.array([g for _, g in received], dtype=np.int64)
    ok = seqs < n
    closing = (seqs[ok] // window) * window + window - 1  # the sample that completed each residual's window
    inside = closing < n
    lat = (got[ok][inside] - sent[closing[inside]]) / 1e3
    return {
        "modules": modules,
        "hosted": hosted,
        "echo": echo,
        "every": window,
        "sent": n * modules,
        "due": due,
        "got": int(inside.sum()),
        "lost": max(0, due - int(inside.sum())),
        "cpu_per_agent": cpu,
        "router_cpu": router_cpu,
        "p50": float(np.percentile(lat, 50)) if lat.size else float("nan"),
        "p99": float(np.percentile(lat, 99)) if lat.size else float("nan"),
        "publisher_behind": behind,
    }


# the hosted count run as long as the target's, to say what this machine holds to the same targets
FIT = 48

HOG = "while True: pass"
# four busy loops on the host's core (the host and they pinned to the last one, the rest free to use the others):
# the host's share of its core falls to a fifth, below what its modules need, while its publisher keeps its pace
HOGS = 4
HOST_CPU = (os.cpu_count() or 1) - 1
OVERLOAD_MODULES = 32
STARVED = f"{HOGS} busy loops on the host's core"
# runs a command pinned to one CPU (the affinity passes to the threads it starts and through exec)
PINNED = "import os, sys; os.sched_setaffinity(0, {int(sys.argv[1])}); os.execv(sys.executable, [sys.executable, *sys.argv[2:]])"


def overload_run(endpoint: str, procs: ProcessGroup, modules: int, phase_s: float) -> dict[str, Any]:
    """A host of ``modules`` fed stamped samples at 1 kHz, calm, then sharing its core with :data:`HOGS` busy
    loops, then calm again.

    What its health and the supervisor's said in each phase: the share of WARN reports, the largest lag, the
    samples missed, the supervisor's level, and one WARN message.
    """
    from mrr_contract.client import SupervisorClient
    from mrr_contract.wire import HealthMsg, decode

    # a threshold the benchmark's hand-made samples stay under: a latched fault (ERROR) would hide a WARN
    common = ["--robot", str(ROBOT_N), "--detector", str(DETECTOR_QUIET), "--connect", endpoint]
    pin = [sys.executable, "-c", PINNED, str(HOST_CPU)]
    procs.start("overload-host", *pin, "-m", "mrr_cli", "agent", "--module", f"1-{modules}", *common)
    expect = ",".join(str(m) for m in range(1, modules + 1))
    procs.mrr("overload-sup", "supervisor", *common[:2], "--connect", endpoint, "--expect", expect)
    s = session(endpoint)
    phases: dict[str, dict[str, Any]] = {}
    current: list[dict[str, Any]] = []
    try:

        def on_health(smp: Any) -> None:
            current.append(decode(HealthMsg, smp.payload.to_bytes()).model_dump())

        sub = s.declare_subscriber(SCALE_KEYS.health("*"), on_health)
        pubs = [s.declare_publisher(SCALE_KEYS.sample(m), encoding=msgpack_encoding()) for m in range(1, modules + 1)]
        time.sleep(3.0 + 0.2 * modules)
        k0 = [0]

        def phase(name: str, seconds: float) -> None:
            current.clear()
            n = int(seconds * 1000)
            worst = [0]
            done = threading.Event()

            def ask_supervisor() -> None:  # beside the samples, twice a second: what a dashboard would show
                client = SupervisorClient(s, robot="scale_chain")
                while not done.wait(0.5):
                    # a starved supervisor may not answer in time: that answer is not counted
                    with contextlib.suppress(Exception):
                        worst[0] = max(worst[0], client.health(timeout=0.5).level)

            def send(k: int) -> None:
                payload = sample(k0[0] + k)
                stamp = s.new_timestamp()  # as mrr sim stamps its samples: an agent reads its lag from it
                for p in pubs:
                    p.put(payload, timestamp=stamp)

            asker = threading.Thread(target=ask_supervisor, daemon=True)
            asker.start()
            paced(n, 1000.0, send)
            done.set()
            asker.join()
            k0[0] += n
            time.sleep(0.5)
            reports = list(current)
            warn = [r for r in reports if r["level"] == 1]
            lags = [r["lag"] for r in reports if r["lag"] is not None]
            phases[name] = {
                "reports": len(reports),
                "warn": len(warn),
                "lag_max": max(lags) if lags else float("nan"),
                "missed": sum(r["missed_recent"] for r in reports),
                "supervisor_worst": worst[0],
                "message": warn[-1]["message"] if warn else "",
            }
            print(f"  {name}: {phases[name]}", file=sys.stderr, flush=True)

        phase("calm", phase_s)
        hogs = [procs.start(f"hog{i}", *pin, "-c", HOG) for i in range(HOGS)]
        phase(STARVED, phase_s)
        procs.stop_many([f"hog{i}" for i in range(len(hogs))])
        phase("calm again", phase_s)
        sub.undeclare()
    finally:
        s.close()
    procs.stop_many(["overload-host", "overload-sup"])
    return phases


ROBOT_N = Path(tempfile.gettempdir()) / "mrr_bench_scale_chain.yaml"
DETECTOR_QUIET = Path(tempfile.gettempdir()) / "mrr_bench_quiet_detector.yaml"


def write_scale_robot(n: int) -> None:
    import yaml

    from mrr_contract.config import load_robot_config

    m = load_robot_config().modules[0].model_dump()
    mods = [{**m, "id": i, "name": None} for i in range(1, n + 1)]
    ROBOT_N.write_text(yaml.safe_dump({"name": "scale_chain", "modules": mods}))
    from mrr_contract.config import load_detector_config

    # every module is joint 1's: its calibrated settings for all
    joint1 = load_detector_config().settings_for(1).model_dump(exclude_none=True)
    DETECTOR_QUIET.write_text(yaml.safe_dump({"defaults": {**joint1, "rho_c": 1000.0}}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    ap.add_argument(
        "--stages",
        default="latency,fault,scale,overload",
        help="comma-separated stages; fewer than all print their figures and leave the document alone",
    )
    args = ap.parse_args()
    stages = [x for x in args.stages.split(",") if x]
    unknown = sorted(set(stages) - {"latency", "fault", "scale", "overload"})
    if unknown:
        ap.error(f"--stages: no stage {', '.join(unknown)} (latency, fault, scale, overload)")
    seconds = 10.0 if args.quick else 60.0
    scale_s = 3.0 if args.quick else 10.0
    write_scale_robot(64)
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for stage in stages:
            procs = ProcessGroup(Path(tmp))
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            procs.mrr("router", "router", "--listen", endpoint)
            time.sleep(0.5)
            try:
                print(f"{stage} ...", file=sys.stderr, flush=True)
                if stage == "latency":
                    results["latency"] = latency_run(endpoint, procs, seconds)
                elif stage == "fault":
                    results["fault"] = fault_run(endpoint, procs, 5 if args.quick else 30, Path(tmp) / "events.jsonl")
                elif stage == "overload":
                    results["overload"] = overload_run(endpoint, procs, OVERLOAD_MODULES, 5.0 if args.quick else 15.0)
                else:
                    results["scale"] = [scale_run(endpoint, procs, n, scale_s) for n in (8, 16, 32)]
                    # the same modules hosted in one process each time (mrr agent --module 1-N), every residual
                    results["scale"] += [scale_run(endpoint, procs, n, scale_s, hosted=True) for n in (8, 16, 32, 64)]
                    # and one residual per 10 samples (--residual-every 10); the target run, then a bare echo of the
                    # same aggregate rate (sequential: side by side on two cores they would measure their contention)
                    results["scale"] += [
                        scale_run(endpoint, procs, n, scale_s, hosted=True, residual_every=10) for n in (32, 48)
                    ]
                    results["target"] = scale_run(endpoint, procs, 64, seconds, hosted=True, residual_every=10)
                    results["echo"] = scale_run(endpoint, procs, 64, seconds, echo=True)
                    # the most this machine holds to the same targets: as long a run, against its own echo
                    results["fit"] = scale_run(endpoint, procs, FIT, seconds, hosted=True, residual_every=10)
                    results["fit_echo"] = scale_run(endpoint, procs, FIT, seconds, echo=True)
                print(f"  {results.get(stage) or results['scale']}", file=sys.stderr, flush=True)
            finally:
                procs.stop_all()
    if len(stages) < 4:
        print(json.dumps({k: v for k, v in results.items() if k in stages}, indent=1))
        return 0
    lat, fault = results["latency"], results["fault"]
    best = max((r["modules"] for r in results["scale"] if r["lost"] == 0 and not r["hosted"]), default=0)
    best_hosted = max(
        (r["modules"] for r in results["scale"] if r["lost"] == 0 and r["hosted"] and r["every"] == 1), default=0
    )
    within = lat["res_p99"] <= 1.5 * lat["echo_p99"]
    lines = [
        *header("Distributed services", "bench_services.py", args.quick),
        "Separate processes on loopback through the embedded router; samples at 1 kHz. Both latency paths cross the",
        "router twice and one other process: bench -> agent -> bench, and bench -> bare Zenoh echo -> bench.",
        "",
        "| what | measured | target | |",
        "|---|---|---|---|",
        f"| sample to residual, p50 / p99 ({lat['samples']:,} samples) | {lat['res_p50']:.0f} / {lat['res_p99']:.0f} us | p99 <= 1000 us | {verdict(lat['res_p99'] <= 1000)} |",
        f"| bare Zenoh echo, same path, same run, p50 / p99 | {lat['echo_p50']:.0f} / {lat['echo_p99']:.0f} us | - | |",
        f"| sample-to-residual p99 against 1.5 x the bare echo's p99 | {lat['res_p99']:.0f} vs {1.5 * lat['echo_p99']:.0f} us | within | {verdict(within)} |",
        f"| fault flag to the supervisor's event, p50 / p99 ({fault['trips']} trips, 3 process hops, its history on disk) | {fault['p50']:.0f} / {fault['p99']:.0f} us | p99 <= 2000 us | {verdict(fault['p99'] <= 2000)} |",
        f"| ... of which: tripping sample to its flagged residual at the bench, p50 / p99 | {fault['flag_p50']:.0f} / {fault['flag_p99']:.0f} us | - | |",
        f"| ... to the agent's health report with the latch at the bench, p50 / p99 | {fault['health_p50']:.0f} / {fault['health_p99']:.0f} us | - | |",
        f"| ... the supervisor's hop, health report to its event (per trip), p50 / p99 | {fault['hop_p50']:.0f} / {fault['hop_p99']:.0f} us | - | |",
        f"| samples lost over {seconds:.0f} s at 1 kHz (agent / echo) | {lat['lost']} / {lat['echo_lost']} | 0 | {verdict(lat['lost'] == 0)} |",
        f"| CPU of one agent at 1 kHz | {100 * lat['cpu']:.1f} % of a core | - | |",
    ]
    lines += [
        "",
        "### Many modules",
        "",
        "Each module's samples at 1 kHz from one publishing process, with congestion control BLOCK as `mrr sim`",
        "publishes them (a receiver that cannot keep up holds the publisher back, which shows as the publisher",
        "falling behind its 1 kHz, rather than the router dropping samples); residuals counted against those due",
        "(one per sample, or with `--residual-every 10` one per 10 samples); latency from the publication of the",
        "sample that completes a residual's window to its receipt, p50 / p99.",
        "",
        "| run | lost / due residuals (samples sent) | CPU per module | the router's CPU | latency p50 / p99 |",
        "|---|---|---|---|---|",
    ]
    for r in [*results["scale"], results["target"], results["echo"], results["fit"], results["fit_echo"]]:
        if r["echo"]:
            how = f"bare Zenoh echo of {r['modules']} modules' samples (one subscription, every sample re-published)"
        elif r["hosted"]:
            how = f"{r['modules']} modules in one host (`--module 1-{r['modules']}`"
            how += f", `--residual-every {r['every']}`)" if r["every"] > 1 else ")"
        else:
            how = f"{r['modules']} agents, one process each"
        secs = r["sent"] / r["modules"] / 1000
        lines.append(
            f"| {how}, {secs:.0f} s | {r['lost']:,} / {r['due']:,} ({r['sent']:,}) | {100 * r['cpu_per_agent']:.2f} % "
            f"| {100 * r['router_cpu']:.0f} % | {r['p50'] / 1e3:.1f} / {r['p99'] / 1e3:.1f} ms |"
        )
    target, echo = results["target"], results["echo"]
    ratio = target["p99"] / echo["p99"]
    fit, fit_echo = results["fit"], results["fit_echo"]
    fit_ratio = fit["p99"] / fit_echo["p99"]
    fits = fit["lost"] == 0 and fit_ratio <= 1.5
    lines += [
        "",
        "| target | measured | | |",
        "|---|---|---|---|",
        f"| most modules at 1 kHz with no sample lost, one process each | {best} | 32 | {verdict(best >= 32)} |",
        f"| most modules at 1 kHz with no residual lost, one host, every residual | {best_hosted} | 64 | {verdict(best_hosted >= 64)} |",
        f"| 64 modules in one host (`--residual-every 10`) for {seconds:.0f} s: lost | {target['lost']:,} | 0 | {verdict(target['lost'] == 0)} |",
        f"| its p99 against the bare echo's of the same aggregate rate (64,000 samples/s) | {target['p99'] / 1e3:.1f} vs {echo['p99'] / 1e3:.1f} ms (x {ratio:.2f}) | <= x 1.5 | {verdict(ratio <= 1.5)} |",
        f"| the publisher of the 64 modules' samples behind its 1 kHz at the end of the {seconds:.0f} s | {target['publisher_behind'] * 1e3:.1f} ms | - | |",
        f"| the same targets at {FIT} modules for {seconds:.0f} s: lost; p99 against the echo's of {FIT * 1000:,} samples/s | {fit['lost']:,}; {fit['p99'] / 1e3:.1f} vs {fit_echo['p99'] / 1e3:.1f} ms (x {fit_ratio:.2f}) | 0; <= x 1.5 | {verdict(fits)} |",
        "",
        "The residuals are counted by the benchmark's own subscriber, so a loss may be the agents' or the"
        " benchmark's; the per-module CPU of a host is its process's CPU divided by the modules it hosts.",
        "",
        f"At 64 modules the host used {100 * 64 * target['cpu_per_agent']:.0f} % of a core, against "
        f"{100 * 64 * echo['cpu_per_agent']:.0f} % for the bare echo that receives and re-publishes the same samples. "
        "Every sample goes through one interpreter thread, which cannot use the second core: Zenoh's delivery of it "
        "to Python, then the agent's own path, the monitor's compiled lane when numba is installed (each measured "
        'alone in "A host\'s cost per sample", `benchmarks/bench_host_path.py`; there, too, why the host declares '
        "each module's sample key). "
        + (
            "64 modules meet both targets here."
            if target["lost"] == 0 and ratio <= 1.5
            else (
                f"{FIT} modules meet both targets for {seconds:.0f} s; 64 miss one."
                if fits
                else f"Even {FIT} modules miss a target in this run."
            )
        ),
        "",
        "### Overload, said",
        "",
        f"A host of {OVERLOAD_MODULES} modules fed stamped samples at 1 kHz (as `mrr sim` stamps them), with a "
        f"supervisor: calm, then sharing its core with {HOGS} busy loops (`{HOG}`; the host and the loops pinned to "
        f"CPU {HOST_CPU}, the publisher, router and supervisor free to run on the others), then calm again. A fifth of "
        "a core is less than the host needs, and its publisher keeps its pace. Each agent's health",
        "carries `lag` (the most a sample was handled after its publisher's timestamp since the last report) and",
        "`missed_recent`, and goes WARN past a 0.5 s lag or 1 % of its samples missed.",
        "",
        "| phase | health reports: WARN / all | largest lag | samples missed | supervisor's worst level | a WARN message |",
        "|---|---|---|---|---|---|",
        *(
            f"| {name} | {p['warn']} / {p['reports']} | {p['lag_max']:.3f} s | {p['missed']:,} | "
            f"{['OK', 'WARN', 'ERROR', 'STALE'][p['supervisor_worst']]} | {p['message'] or '-'} |"
            for name, p in results["overload"].items()
        ),
        "",
    ]
    publish(args.out, "services", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
