"""Benchmark: what a fresh `mrr detect` spends before its first sample, and its wall time on 600 000 samples.

Run: ``./run bench`` (or ``python benchmarks/bench_startup.py [--quick]``). Updates its section of
``docs/benchmarks.md`` (reported, never asserted). Each figure is the median of fresh processes: the import of
numba, of pyarrow's CSV module and of the ``mrr`` command alone (``python -c "import X"``, the interpreter's own
start-up included), then ``mrr detect`` over a two-module log of 600 002 samples that ``mrr synth --duration 300``
writes, CSV in and CSV out, and CSV in and Parquet out. Issue 25's target for CSV to CSV is 1 M samples/s,
start-up included: 0.6 s in all for this log, which the imports alone say whether it can be had.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict  # noqa: E402

MRR = [sys.executable, "-m", "mrr_cli"]
SAMPLES = 600_002  # mrr synth --duration 300: two modules at 1 kHz, t = 0 to 300 s


def wall(argv: list[str], reps: int) -> float:
    """The median wall time of ``reps`` fresh runs of ``argv`` [s] (each must succeed)."""
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one run of each instead of five (imports) and three")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    args = ap.parse_args()
    reps_import, reps_detect = (1, 1) if args.quick else (5, 3)
    imports = {
        "numba": wall([sys.executable, "-c", "import numba"], reps_import),
        "pyarrow.csv": wall([sys.executable, "-c", "import pyarrow.csv"], reps_import),
        "mrr_cli.main": wall([sys.executable, "-c", "import mrr_cli.main"], reps_import),
        "nothing (the interpreter)": wall([sys.executable, "-c", "pass"], reps_import),
    }
    print(imports, file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="mrr-bench-startup-") as tmp:
        log = Path(tmp) / "l600k.csv"
        subprocess.run([*MRR, "synth", "--duration", "300", "--out", str(log)], check=True, capture_output=True)
        detect = {
            out: wall([*MRR, "detect", "--samples", str(log), "--out", str(Path(tmp) / out), "--quiet"], reps_detect)
            for out in ("residuals.csv", "residuals.parquet")
        }
    print(detect, file=sys.stderr)
    csv_rate = SAMPLES / detect["residuals.csv"]
    lines = header("What a fresh `mrr detect` spends before its first sample", "bench_startup.py", args.quick)
    lines += [
        f"Medians of fresh processes ({reps_import} for each import, {reps_detect} for each `mrr detect`), the "
        "interpreter's start-up included.",
        "",
        "| what | wall | target | |",
        "|---|---|---|---|",
        *(f'| `python -c "import {name}"` | {t:.2f} s | - | |' for name, t in imports.items() if "(" not in name),
        f'| `python -c "pass"` (the interpreter alone) | {imports["nothing (the interpreter)"]:.2f} s | - | |',
        f"| `mrr detect`, {SAMPLES:,} samples, CSV in, CSV out | {detect['residuals.csv']:.2f} s "
        f"({csv_rate / 1e3:,.0f} k samples/s) | >= 1 M samples/s (0.60 s) | {verdict(csv_rate >= 1e6)} |",
        f"| `mrr detect`, {SAMPLES:,} samples, CSV in, Parquet out | {detect['residuals.parquet']:.2f} s "
        f"({SAMPLES / detect['residuals.parquet'] / 1e3:,.0f} k samples/s) | - | |",
        "",
        f"numba's import alone takes {imports['numba'] / 0.6:.0%} of the 0.6 s the target leaves for the whole run.",
    ]
    publish(args.out, "bench-startup", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
