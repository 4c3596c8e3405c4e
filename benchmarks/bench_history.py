"""The supervisor's event history at size (not a test: figures are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_history.py [--quick] [--events N]``). Writes its section of
``docs/benchmarks.md``. One process, no Zenoh: the history (``supervisor.history.EventHistory``) as the supervisor
uses it, on a file in a temporary folder:

- ``--events`` events (default 200 000; a fault, its diagnosis and a reset every 3 of them, on 8 modules) recorded
  with group commit, 100 at a time, then the file opened again as a restarted supervisor would;
- the memory the history holds (tracemalloc: Python's allocations while it is open), at the end and after the
  restart;
- a ``since`` query for the 10 newest events (a dashboard's poll), for events from the middle of the file, and
  ``has`` (the supervisor's "already on record?"), median of repeated calls;
- the time one fsync takes on that disk, for scale.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish  # noqa: E402
from mrr_contract.kinds import EventKind  # noqa: E402
from mrr_contract.wire import DiagnosisMsg  # noqa: E402
from supervisor.history import RECENT_KEPT, EventHistory  # noqa: E402

DIAGNOSIS = DiagnosisMsg(kind="bias", onset=1.0, zeta=-0.5, zeta_ci=0.01, parameter=-0.5, explained=0.99, ended=False)


def fill(h: EventHistory, n: int) -> None:
    for i in range(n):
        module, dt = i % 8 + 1, float(i // 3)
        kind: EventKind = ("fault", "diagnosis", "reset")[i % 3]
        h.record(kind, module, 1.7e9 + i, "x" * 40, dt, DIAGNOSIS if kind == "diagnosis" else None)
        if i % 100 == 99:
            h.commit()
    h.commit()


def median_us(call: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        call()
        times.append((time.perf_counter() - t) * 1e6)
    return statistics.median(times)


def fsync_us(folder: Path) -> float:
    path = folder / "probe"
    times = []
    with open(path, "a") as f:
        for _ in range(200):
            f.write("x" * 300 + "\n")
            f.flush()
            t = time.perf_counter()
            os.fsync(f.fileno())
            times.append((time.perf_counter() - t) * 1e6)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20 000 events (a smoke run)")
    ap.add_argument("--events", type=int, help="events recorded (default 200 000)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    n = args.events or (20_000 if args.quick else 200_000)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = folder / "events.jsonl"
        t0 = time.perf_counter()
        h = EventHistory(path, group_commit=True)
        fill(h, n)
        record_s = time.perf_counter() - t0
        h.close()
        tracemalloc.start()
        h = EventHistory(path, group_commit=True)
        fill(h, n // 10)  # the memory of a history that has grown: what it keeps while recording
        held_mb = tracemalloc.get_traced_memory()[0] / 1e6
        tracemalloc.stop()
        total = n + n // 10
        newest = median_us(lambda: h.since(total - 10), 200)
        middle = median_us(lambda: h.since(total // 2), 3)
        known = median_us(lambda: h.has("fault", 8, float((n - 3) // 3)), 1000)
        h.close()
        t0 = time.perf_counter()
        EventHistory(path, group_commit=True).close()
        open_s = time.perf_counter() - t0  # timed without tracemalloc, which slows every allocation
        tracemalloc.start()
        again = EventHistory(path, group_commit=True)
        reopened_mb = tracemalloc.get_traced_memory()[0] / 1e6
        tracemalloc.stop()
        assert [e.seq for e in again.since(total - 3)] == [total - 2, total - 1, total]
        again.close()
        size_mb = path.stat().st_size / 1e6
        sync = fsync_us(folder)
    lines = [
        *header("The supervisor's event history at size", "bench_history.py", args.quick),
        f"{n:,} events (a fault, its diagnosis and a reset, on 8 modules) recorded 100 to an fsync, then the file "
        f"opened again and {n // 10:,} more recorded: {total:,} in a file of {size_mb:.0f} MB. The history keeps the "
        f"newest {RECENT_KEPT:,} in memory and reads older ones back.",
        "",
        "| what | measured |",
        "|---|---|",
        f"| recording, 100 events a commit | {n / record_s:,.0f} events/s |",
        f"| memory the history holds: opened on them and recording {n // 10:,} more / opened again (tracemalloc) | "
        f"{held_mb:.1f} / {reopened_mb:.1f} MB |",
        f"| opening the file of {total:,} again (a restarted supervisor) | {open_s:.2f} s |",
        f"| `since` the 10 newest (a dashboard's poll), median | {newest:.0f} us |",
        f"| `since` the middle of the file ({total - total // 2:,} events, the older ones read from the file), median | "
        f"{middle / 1e3:.0f} ms |",
        f"| `has` (a fault already on record?), median | {known:.1f} us |",
        f"| one fsync on this disk, median | {sync:.0f} us |",
    ]
    publish(args.out, "history", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
