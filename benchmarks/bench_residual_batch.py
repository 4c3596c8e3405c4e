"""Benchmark: every residual from 64 modules, batched (``mrr agent --module 1-64 --residual-batch 10``).

Run: ``./run bench`` (or ``python benchmarks/bench_residual_batch.py [--quick]``). Updates its section of
``docs/benchmarks.md`` (reported, never asserted). On loopback through an embedded router, this process publishes
64 modules' samples at 1 kHz each (congestion control BLOCK, as ``mrr sim`` does) and subscribes to their
residuals:

1. the host: ``mrr agent --module 1-64 --residual-batch N``, every residual, N to a ``ResidualBatchMsg``;
2. a bare Zenoh echo of the same batching: one subscription to every module's samples, each module's payloads
   re-published N at a time as one msgpack list (no decoding, no detector), for the same aggregate rate.

Each N of ``--batches`` (10 and 50).

One after the other (side by side on two cores they would measure their contention). Counted: the residuals that
came against those due (every sample's); module 1's latency from the publication of the sample that completes a
batch (its last) to the batch's receipt, p50 / p99, and from each sample's own publication (the wait for the
batch to fill included). The issue's targets: none lost, and module 1's p99 at most 1.5 x the echo's.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict  # noqa: E402
from benchmarks.bench_services import (  # noqa: E402
    DETECTOR_QUIET,
    ROBOT_N,
    SCALE_KEYS,
    cpu_seconds,
    publish_paced,
    sample,
    sample_publishers,
    session,
    write_scale_robot,
)
from mrr_cli.processes import ProcessGroup, free_port  # noqa: E402

MODULES = 64
BATCH = 10
BATCHES = "10,50"
STEADY_AFTER = 10.0  # [s]: the latency after the run's first seconds, apart

# each module's sample payloads, BATCH at a time, as one msgpack list on bench/pong/<module>
BATCH_ECHO = """
import sys, json, threading, msgpack, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
n = int(sys.argv[3])
with zenoh.open(conf) as s:
    pubs, held = {}, {}
    def echo(smp):
        m = str(smp.key_expr).split("/")[3]
        rows = held.setdefault(m, [])
        rows.append(smp.payload.to_bytes())
        if len(rows) >= n:
            pub = pubs.get(m) or pubs.setdefault(m, s.declare_publisher("bench/pong/" + m))
            pub.put(msgpack.packb(rows))
            held[m] = []
    sub = s.declare_subscriber(sys.argv[2], echo)
    threading.Event().wait()
"""


def run(endpoint: str, procs: ProcessGroup, seconds: float, echo: bool, batch: int = BATCH) -> dict[str, Any]:
    """The host (or the echo) fed :data:`MODULES` modules at 1 kHz for ``seconds``: residuals and latency."""
    if echo:
        name = "batch-echo"
        worker = procs.start(name, sys.executable, "-c", BATCH_ECHO, endpoint, SCALE_KEYS.sample("*"), str(batch))
    else:
        name = "batch-host"
        # a threshold the hand-made samples stay under (bench_services' scale runs): no flag, the steady load
        common = ["--robot", str(ROBOT_N), "--detector", str(DETECTOR_QUIET), "--connect", endpoint]
        worker = procs.mrr(name, "agent", "--module", f"1-{MODULES}", *common, "--residual-batch", str(batch))
    s = session(endpoint)
    n = int(seconds * 1000)
    sent = np.zeros(n, dtype=np.int64)
    counts: dict[str, int] = {}  # residuals received per module
    gaps: dict[str, int] = {}  # seqs skipped per module
    last: dict[str, int] = {}
    own1: list[tuple[int, int]] = []  # module 1: (seq, receipt [ns]) of every residual
    closing1: list[tuple[int, int]] = []  # module 1: (the batch's last seq, receipt [ns])
    lock = threading.Lock()
    try:

        def on_batch(smp: Any) -> None:
            now = time.perf_counter_ns()
            module = str(smp.key_expr).split("/")[-1 if echo else -2]
            body = msgpack.unpackb(smp.payload.to_bytes())
            seqs = [msgpack.unpackb(p)["seq"] for p in body] if echo else body["seq"]
            with lock:
                counts[module] = counts.get(module, 0) + len(seqs)
                before = last.get(module, seqs[0] - 1)
                gaps[module] = gaps.get(module, 0) + max(0, seqs[0] - before - 1) + (seqs[-1] - seqs[0] + 1 - len(seqs))
                last[module] = seqs[-1]
                if module == "1":
                    own1.extend((q, now) for q in seqs)
                    closing1.append((seqs[-1], now))

        key = "bench/pong/*" if echo else SCALE_KEYS.residuals("*")
        sub = s.declare_subscriber(key, on_batch)
        pubs = sample_publishers(s, SCALE_KEYS, MODULES)
        time.sleep(3.0 + 0.2 * MODULES)
        router = procs.procs["router"].pid
        cpu0, router0 = cpu_seconds(worker.pid), cpu_seconds(router)
        w0 = publish_paced(pubs, sample, sent)
        behind = time.perf_counter() - w0 - seconds
        time.sleep(1.5)  # the last batches in (and the host's heartbeat flush of what it held)
        wall = time.perf_counter() - w0
        cpu, router_cpu = (cpu_seconds(worker.pid) - cpu0) / wall, (cpu_seconds(router) - router0) / wall
        sub.undeclare()
        for p in pubs:
            p.undeclare()
    finally:
        s.close()
    procs.stop_many([name])
    with lock:
        got = sum(counts.values())
        missing = sum(gaps.values())
        own = np.array([(t - sent[q]) / 1e3 for q, t in own1 if q < n])
        closing = np.array([(t - sent[q]) / 1e3 for q, t in closing1 if q < n])
        steady = np.array([(t - sent[q]) / 1e3 for q, t in closing1 if STEADY_AFTER * 1000 <= q < n])
    due = MODULES * n
    return {
        "echo": echo,
        "due": due,
        "got": got,
        "lost": max(0, due - got),
        "gaps": missing,
        "modules_heard": len(counts),
        "cpu": cpu,
        "router_cpu": router_cpu,
        "p50": float(np.percentile(closing, 50)),
        "p99": float(np.percentile(closing, 99)),
        "steady_p99": float(np.percentile(steady, 99)),
        "own_p50": float(np.percentile(own, 50)),
        "own_p99": float(np.percentile(own, 99)),
        "batches_1": len(closing1),
        "publisher_behind": behind,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="20 s runs instead of 60 s (a smoke run: the steady p99 is of the samples after the first 10 s)",
    )
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    ap.add_argument(
        "--batches",
        default=BATCHES,
        help=f"comma-separated residuals to a message, a host and an echo each ({BATCHES})",
    )
    args = ap.parse_args()
    batches = [int(b) for b in args.batches.split(",") if b]
    seconds = 2 * STEADY_AFTER if args.quick else 60.0
    write_scale_robot(MODULES)
    results: dict[tuple[int, str], dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for batch in batches:
            for what in ("host", "echo"):
                procs = ProcessGroup(Path(tmp))
                endpoint = f"tcp/127.0.0.1:{free_port()}"
                procs.mrr("router", "router", "--listen", endpoint)
                time.sleep(0.5)
                try:
                    print(f"{what}, batches of {batch} ...", file=sys.stderr, flush=True)
                    results[batch, what] = run(endpoint, procs, seconds, echo=what == "echo", batch=batch)
                    print(f"  {results[batch, what]}", file=sys.stderr, flush=True)
                finally:
                    procs.stop_all()
    rows, targets = [], []
    for batch in batches:
        host, echo = results[batch, "host"], results[batch, "echo"]
        ratio, steady = host["p99"] / echo["p99"], host["steady_p99"] / echo["steady_p99"]
        # BLOCK: a host that cannot keep up loses nothing but holds the publisher back, below 1 kHz
        kept_up = host["lost"] == 0 and host["gaps"] == 0 and host["publisher_behind"] < 0.01 * seconds
        for label, r in (
            (f"`mrr agent --module 1-{MODULES} --residual-batch {batch}`", host),
            (f"bare Zenoh echo, {batch} samples of a module to a message", echo),
        ):
            rows.append(
                f"| {label} | {r['lost']:,} / {r['due']:,} ({r['gaps']:,} by seq) | {r['p50'] / 1e3:.1f} / "
                f"{r['p99'] / 1e3:.1f} ms | {r['steady_p99'] / 1e3:.1f} ms | {r['own_p50'] / 1e3:.1f} / "
                f"{r['own_p99'] / 1e3:.1f} ms | {100 * r['cpu']:.0f} % | {100 * r['router_cpu']:.0f} % | "
                f"{r['publisher_behind'] * 1e3:.0f} ms |"
            )
        targets += [
            f"| `--residual-batch {batch}`: every residual of {MODULES} modules at 1 kHz for {seconds:.0f} s, none "
            f"lost, the publisher not held back (under 1 % of the run) | {host['lost']:,} lost, held back "
            f"{host['publisher_behind']:.1f} s | 0 | {verdict(kept_up)} |",
            f"| `--residual-batch {batch}`: module 1's p99 against the echo's of the same batching | "
            f"{host['p99'] / 1e3:.1f} vs {echo['p99'] / 1e3:.1f} ms (x {ratio:.2f}); after the first "
            f"{STEADY_AFTER:.0f} s x {steady:.2f} | <= x 1.5 | {verdict(ratio <= 1.5)} |",
        ]
    lines = [
        *header("Every residual from 64 modules", "bench_residual_batch.py", args.quick),
        f"{MODULES} modules' samples at 1 kHz each for {seconds:.0f} s from one publishing process (congestion control",
        "BLOCK, as `mrr sim`), on loopback through the embedded router; the host, every residual N to a",
        "`ResidualBatchMsg` (docs/protocol.md), then a bare Zenoh echo that re-publishes each module's samples N to a",
        "message, for the same aggregate rate, one after the other. Module 1's latency: from the publication of the",
        "sample that completes a batch to the batch's receipt (over the run, and after its first "
        f"{STEADY_AFTER:.0f} s), and from",
        "each sample's own publication (the batch's filling included). No sample flags (a threshold above the",
        "stream's residual): the steady load.",
        "",
        "| run | residuals lost / due (of them missing by seq) | module 1, batch's last sample to receipt, p50 / p99 "
        f"| the same p99 after {STEADY_AFTER:.0f} s | module 1, each sample to receipt, p50 / p99 | CPU of the host "
        "(echo) | the router's CPU | publisher behind its 1 kHz at the end |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "| target | measured | | |",
        "|---|---|---|---|",
        *targets,
        "",
        "One message per residual (`mrr agent --module 1-64`, no batching) loses most of them on this machine: "
        'the "Many modules" table of "Distributed services" (`bench_services.py`) has that run.',
        "",
    ]
    publish(args.out, "residual_batch", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
