"""Benchmarks of the diagnosis of a flag, as an agent runs it (not a test: figures are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_diagnosis.py [--quick]``). Writes its section of
``docs/benchmarks.md`` with the machine and the date.

Measured, on the bundled example log (the paper's ramp on joint 1, flagged at 29.088 s), through
:class:`~module_agent.monitor.ModuleMonitor` with the shipped detector:

- the agent's per-sample cost, ``on_payload`` (decode, detect, keep the sample for a diagnosis), median of
  repeated passes over 20 s of module 1's samples;
- the diagnosis job (:meth:`~module_agent.monitor.DiagnosisJob.run`) at the agent's first look (0.3 s of
  samples after the flag) and at its last (10 s after), median of repeated runs: the CPU a diagnosis
  takes on its own thread.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import msgpack

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish  # noqa: E402
from module_agent.diagnosis_queue import diagnose  # noqa: E402
from module_agent.factory import build_detector  # noqa: E402
from module_agent.monitor import DiagnosisJob, ModuleMonitor  # noqa: E402
from mrr_contract.config import load_detector_config, load_robot_config  # noqa: E402
from mrr_contract.logs import read_sample_log  # noqa: E402

EXAMPLE = ROOT / "examples" / "two_link_ramp_fault.csv.gz"


def payloads(until: float) -> list[tuple[float, bytes]]:
    """Module 1's samples of the example up to ``until`` [s], as its hardware would put them."""
    log = read_sample_log(EXAMPLE)
    out = []
    for k in log.rows_of(1):
        if log.t[k] > until:
            break
        sample = {"t": float(log.t[k]), "seq": int(k), "q": float(log.q[k]), "qd": float(log.qd[k])}
        sample |= {"tau_cmd": float(log.tau_cmd[k]), "tau_s": float(log.tau_s[k])}
        out.append((float(log.t[k]), msgpack.packb(sample)))
    return out


def fresh_monitor() -> ModuleMonitor:
    robot = load_robot_config()
    return ModuleMonitor(1, build_detector(robot, load_detector_config(robot=robot), 1))


def bench_per_sample(repeats: int) -> dict[str, float]:
    samples = payloads(20.0)
    per = []
    for _ in range(repeats):
        m = fresh_monitor()
        t0 = time.perf_counter()
        for t, p in samples:
            m.on_payload(p, t)
        per.append((time.perf_counter() - t0) / len(samples) * 1e6)
    return {"median_us": statistics.median(per), "samples": float(len(samples))}


def job_at(look: float) -> DiagnosisJob:
    """The job an agent hands out with every sample up to ``look`` [s] (after the example's flag)."""
    m = fresh_monitor()
    for t, p in payloads(look):
        m.on_payload(p, t)
    job = m.diagnosis_job()
    if job is None:
        raise RuntimeError(f"no diagnosis due by {look} s")
    return job


def bench_job(look: float, repeats: int) -> dict[str, Any]:
    job = job_at(look)
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = diagnose(job)  # as the agent's queue runs it (numpy's BLAS on one thread)
        runs.append(time.perf_counter() - t0)
    kind = result if isinstance(result, str) else result.kind
    return {"median_s": statistics.median(runs), "samples": job.t.size, "kind": kind}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"), help="markdown file to write")
    args = ap.parse_args()
    reps = 2 if args.quick else 7
    print("per sample ...", file=sys.stderr, flush=True)
    step = bench_per_sample(reps)
    print(f"  {step}", file=sys.stderr)
    print("diagnosis jobs ...", file=sys.stderr, flush=True)
    first = bench_job(29.088 + 0.3, reps)
    last = bench_job(30.5, reps)  # the example ends at 30.5 s: the look with every sample it has
    print(f"  {first} {last}", file=sys.stderr)
    lines = [
        *header("The diagnosis of a flag, as an agent runs it", "bench_diagnosis.py", args.quick),
        "The bundled example (the paper's ramp on joint 1, flagged at 29.088 s) through `ModuleMonitor` and",
        "the shipped detector. The diagnosis runs in its process's queue of diagnoses (a thread for one agent, a",
        "worker process for a host): its time is CPU spent once per look (0.3 s after the flag, then every",
        "second), not on the samples' path.",
        "",
        "| what | samples | median |",
        "|---|---|---|",
        f"| `ModuleMonitor.on_payload` per sample (decode, detect, keep for a diagnosis) | {step['samples']:,.0f} | "
        f"{step['median_us']:.2f} us |",
        f"| diagnosis job at the first look, 0.3 s after the flag ({first['kind']}) | {first['samples']:,.0f} | "
        f"{first['median_s'] * 1e3:.0f} ms |",
        f"| diagnosis job at the log's end, 1.4 s after the flag ({last['kind']}) | {last['samples']:,.0f} | "
        f"{last['median_s'] * 1e3:.0f} ms |",
        "",
    ]
    publish(args.out, "diagnosis", lines)
    print(f"written to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
