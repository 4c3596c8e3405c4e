"""Benchmark of the evaluation study, `mrr evaluate` (not a test: the target is reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_study.py``; ``--quick`` runs a fifth of the fault runs
and fault-free hours). Runs the shipped study from scratch as a user does, in a fresh process on every
core, and updates its section of ``docs/benchmarks.md``: runs, simulated hours, wall time, and the
batch plant's speed per robot, against the target of at least 500 runs in at most 15 minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a fifth of the study (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    ap.add_argument("--keep", metavar="DIR", help="run the study into DIR and keep it (default: a temporary folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        tmp = args.keep or scratch
        cmd = [sys.executable, "-m", "mrr_cli", "evaluate", "--out", tmp, "--fresh", "--quiet"]
        if args.quick:
            cmd += ["--fault-runs", "30", "--fault-free-hours", "0.24", "--calibration-runs", "4"]
        print("mrr evaluate ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True)
        wall = time.perf_counter() - t0
        results = json.loads((Path(tmp) / "results.json").read_text())
        records = [json.loads(line) for line in (Path(tmp) / "runs.jsonl").read_text().splitlines()]
    runs = results["runs"]
    total = runs["calibration"] + runs["fault_free"] + runs["fault"] + runs.get("commissioning", 0)
    per_robot: dict[str, list[float]] = {}
    for rec in records:
        per_robot.setdefault(rec["robot"], []).append(rec["seconds"])
    durations = {r["id"]: r for r in records}
    study = results["study"]
    rows = []
    for robot, secs in per_robot.items():
        simulated = sum(
            study["fault_free_duration"] if durations[i]["role"] == "fault_free" else study["fault_duration"]
            for i in durations
            if durations[i]["robot"] == robot
        )
        rows.append(f"| {robot} | {len(secs)} | {simulated / 3600:.2f} h | {simulated / sum(secs):.1f} |")
    ok = total >= 500 and wall <= 15 * 60
    lines = [
        *header("Evaluation study, `mrr evaluate`", "bench_study.py", args.quick),
        f"The shipped study (`configs/studies/default.yaml`, seed {results['seed']}) from scratch in a fresh "
        f"process with {os.cpu_count()} worker process(es): simulation of every run (batches of runs stepped "
        "together), six detectors over the same samples, scoring, `results.json` and `report.md`.",
        "",
        "| what | measured | target | |",
        "|---|---|---|---|",
        f"| runs (calibration / fault-free / fault) | {total} ({runs['calibration']} / {runs['fault_free']} / "
        f"{runs['fault']}) | >= 500 | {verdict(total >= 500)} |",
        f"| simulated | {results['simulated_seconds'] / 3600:.1f} h | - | |",
        f"| wall time | {wall / 60:.1f} min | <= 15 min | {verdict(wall <= 15 * 60)} |",
        f"| both together | {total} runs in {wall / 60:.1f} min | 500 in 15 min | {verdict(ok)} |",
        "",
        "Per robot, report runs only: simulated time per second of a worker's time (plant and all six detectors):",
        "",
        "| robot | runs | simulated | simulated s per worker s |",
        "|---|---|---|---|",
        *rows,
        "",
    ]
    publish(args.out, "study", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
