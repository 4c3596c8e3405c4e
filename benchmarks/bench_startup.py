"""Benchmark: what a fresh `mrr detect` spends before its first sample, and its wall time on 600 000 samples.

Run: ``./run bench`` (or ``python benchmarks/bench_startup.py [--quick]``). Updates its section of
``docs/benchmarks.md`` (reported, never asserted). Each figure is the median of fresh processes: the import of
numba, of the compiled kernels loaded, of pyarrow's CSV module and of the ``mrr`` command alone (``python -c
"import X"``, the interpreter's own start-up included), ``mrr detect`` over a 2 002-sample log (the fixed cost),
then ``mrr detect`` over a two-module log of 600 002 samples that ``mrr synth --duration 300``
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
    # what `python -c CODE` costs, for each CODE
    imports = {
        code: wall([sys.executable, "-c", code], reps_import)
        for code in (
            "import numba",
            "from module_agent import compiled; compiled.warm_up()",
            "import pyarrow.csv",
            "import mrr_cli.main",
            "pass",
        )
    }
    print(imports, file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="mrr-bench-startup-") as tmp:
        log, tiny = Path(tmp) / "l600k.csv", Path(tmp) / "l2k.csv"
        subprocess.run([*MRR, "synth", "--duration", "300", "--out", str(log)], check=True, capture_output=True)
        subprocess.run([*MRR, "synth", "--duration", "1", "--out", str(tiny)], check=True, capture_output=True)
        detect = {
            out: wall([*MRR, "detect", "--samples", str(log), "--out", str(Path(tmp) / out), "--quiet"], reps_detect)
            for out in ("residuals.csv", "residuals.parquet")
        }
        fixed = wall(
            [*MRR, "detect", "--samples", str(tiny), "--out", str(Path(tmp) / "r.csv"), "--quiet"], reps_import
        )
    print(detect, file=sys.stderr)
    csv_rate = SAMPLES / detect["residuals.csv"]
    lines = header("What a fresh `mrr detect` spends before its first sample", "bench_startup.py", args.quick)
    lines += [
        f"Medians of fresh processes ({reps_import} for each import, {reps_detect} for each `mrr detect`), the "
        "interpreter's start-up included.",
        "",
        "| what | wall | target | |",
        "|---|---|---|---|",
        *(f'| `python -c "{code}"` | {t:.2f} s | - | |' for code, t in imports.items() if code != "pass"),
        f'| `python -c "pass"` (the interpreter alone) | {imports["pass"]:.2f} s | - | |',
        f"| `mrr detect`, {SAMPLES:,} samples, CSV in, CSV out | {detect['residuals.csv']:.2f} s "
        f"({csv_rate / 1e3:,.0f} k samples/s) | >= 1 M samples/s (0.60 s) | {verdict(csv_rate >= 1e6)} |",
        f"| `mrr detect`, {SAMPLES:,} samples, CSV in, Parquet out | {detect['residuals.parquet']:.2f} s "
        f"({SAMPLES / detect['residuals.parquet'] / 1e3:,.0f} k samples/s) | - | |",
        f"| `mrr detect`, 2,002 samples (`mrr synth --duration 1`), CSV in, CSV out: the fixed cost | {fixed:.2f} s "
        "| - | |",
        "",
        f"numba's import alone takes {imports['import numba'] / 0.6:.0%} of the 0.6 s the target leaves for the whole run; "
        f"with the kernels loaded (numba sets up its compiler's target on the first call of a cached kernel) "
        f"{imports['from module_agent import compiled; compiled.warm_up()'] / 0.6:.0%}, and `mrr detect` over a log of 2,002 "
        f"samples {fixed / 0.6:.0%}.",
    ]
    publish(args.out, "bench-startup", lines)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
