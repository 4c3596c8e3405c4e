"""Benchmarks of the detector core and of `mrr detect` (not a test: targets are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_detector.py [--quick]``). Writes
``docs/benchmarks.md`` with the machine, the date and the figures.

Measured:
- per-sample step cost of :class:`FaultDetector` (median of repeated runs), beside a
  plain-float implementation of the same equations (no validation, no inspection) in
  the same run, for reference;
- the compiled kernel (numba, the default path) on one module, per sample;
- batch throughput of :class:`BatchFaultDetector` and of the compiled
  :class:`~module_agent.compiled.CompiledBatchFaultDetector` in module-steps per second,
  N = 1000 and N = 10 000;
- `mrr detect` throughput in samples per second over two-module logs of 600 000 and
  6 000 000 samples, as a user runs it (a fresh process: start-up, reading, detection,
  writing), for each engine and each format (CSV, Parquet).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict  # noqa: E402
from module_agent import compiled  # noqa: E402
from module_agent.core import BatchFaultDetector, DetectorParams, FaultDetector, ModuleModel  # noqa: E402
from mrr_contract.config import load_robot_config  # noqa: E402
from mrr_contract.logs import SampleLog, write_sample_log  # noqa: E402
from sim_bus.prescribed import PrescribedMotion, synthesize_robot_log  # noqa: E402

THETA = (0.12, 0.015, 0.0152, 100.0)
MODEL = ModuleModel(rotor_inertia=1.68e-5, gear_ratio=101.0, g1=4.9, g2=0.6)
PARAMS = DetectorParams(theta_hat0=(0.12 * 1.3, 0.015 * 0.7, 0.0152 * 1.3, 100.0 * 0.7), t_c=3.0, rho_c=7e-3)


def motion(n: int, h: float = 1e-3, seed: int = 0) -> tuple[list[float], list[float], list[float], list[float]]:
    """A sum-of-sines joint motion (|qd| <= ~2 rad/s) and plausible torques."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * h
    qd = 1.0 * np.cos(1.3 * t) + 0.9 * np.cos(3.1 * t + 1.0) + 0.2 * rng.standard_normal(n) * 1e-2
    tau_s = 0.8 * np.sin(0.9 * t) + 0.3 * np.cos(2.1 * t)
    tau = 0.02 * np.sin(1.3 * t) + 0.12 * qd + 0.015 * np.sign(qd)
    return t.tolist(), qd.tolist(), tau_s.tolist(), tau.tolist()


def plain_float_detector(t: list[float], qd: list[float], tau_s: list[float], tau_cmd: list[float]) -> float:
    """Reference: eq (4)-(34) in plain floats, uniform h, diagonal Gamma, no checks, no inspection."""
    alpha, beta, h = 1.0, 10.0, t[1] - t[0]
    x = beta * h
    a = math.exp(-x)
    c_prev = (-math.expm1(-x) - x * a) / (x * x)
    bp, bn = alpha * h * c_prev, alpha * h * (-math.expm1(-x) / x - c_prev)
    M, ig, g1, g2 = MODEL.M, 1.0 / MODEL.gear_ratio, MODEL.g1, MODEL.g2
    G0, G1, G2, G3 = 3.5, 2.0, 2.25, 3.0
    th0, th1, th2, th3 = PARAMS.theta_hat0
    tf = d = y0 = y1 = y2 = y3 = kf = 0.0
    u = (0.0,) * 6
    e = 0.0
    for k in range(len(t)):
        v, ts, tc = qd[k], tau_s[k], tau_cmd[k]
        s = 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)
        at = abs(ts)
        q2 = v * v
        E = math.exp(-th3 * q2)
        Y1 = (1.0 + g1 * at + g2 * at * at) * s
        Psi = E * s
        Y3 = -th2 * q2 * Psi
        kk = ts * ig + th2 * th3 * q2 * E * s
        tf = a * tf + bp * u[0] + bn * tc
        y0 = a * y0 + bp * u[1] + bn * v
        y1 = a * y1 + bp * u[2] + bn * Y1
        y2 = a * y2 + bp * u[3] + bn * Psi
        y3 = a * y3 + bp * u[4] + bn * Y3
        kf = a * kf + bp * u[5] + bn * kk
        d *= a
        e = tf - (M * (alpha * v - beta * y0) + d + y0 * th0 + y1 * th1 + y2 * th2 + y3 * th3 + kf)
        norm = math.sqrt(th0 * th0 + th1 * th1 + th2 * th2 + th3 * th3)
        sig = min(max(0.1 * (norm / 150.0 - 1.0), 0.0), 0.1)
        w = h * e / (1.0 + h * (G0 * y0 * y0 + G1 * y1 * y1 + G2 * y2 * y2 + G3 * y3 * y3))
        th0 = (th0 + G0 * y0 * w) / (1.0 + h * sig * G0)
        th1 = (th1 + G1 * y1 * w) / (1.0 + h * sig * G1)
        th2 = (th2 + G2 * y2 * w) / (1.0 + h * sig * G2)
        th3 = (th3 + G3 * y3 * w) / (1.0 + h * sig * G3)
        u = (tc, v, Y1, Psi, Y3, kk)
    return e


def bench_step(n: int, repeats: int) -> dict[str, float]:
    t, qd, ts, tc = motion(n)
    per_step, plain = [], []
    for _ in range(repeats):
        det = FaultDetector(MODEL, PARAMS)
        step = det.step
        t0 = time.perf_counter()
        for k in range(n):
            step(t[k], qd[k], ts[k], tc[k])
        per_step.append((time.perf_counter() - t0) / n)
        t0 = time.perf_counter()
        plain_float_detector(t, qd, ts, tc)
        plain.append((time.perf_counter() - t0) / n)
    return {
        "median_us": statistics.median(per_step) * 1e6,
        "p10_us": float(np.percentile(per_step, 10)) * 1e6,
        "p90_us": float(np.percentile(per_step, 90)) * 1e6,
        "plain_median_us": statistics.median(plain) * 1e6,
    }


def bench_kernel(n: int, repeats: int) -> float:
    """The compiled kernel on one module: ns per sample, median (after a warm-up call that loads it)."""
    t, qd, ts, tc = (np.asarray(x) for x in motion(n))
    compiled.warm_up()
    walls = []
    for _ in range(repeats):
        det = FaultDetector(MODEL, PARAMS)
        t0 = time.perf_counter()
        compiled.run_detector_arrays(det, t, qd, ts, tc)
        walls.append((time.perf_counter() - t0) / n)
    return statistics.median(walls) * 1e9


def bench_batch(N: int, steps: int, repeats: int, kind: type) -> dict[str, float]:
    rng = np.random.default_rng(N)
    b = kind([MODEL] * N, PARAMS)
    qd = rng.uniform(-2.0, 2.0, N)
    ts = rng.uniform(-1.0, 1.0, N)
    tc = rng.uniform(-0.1, 0.1, N)
    t = np.zeros(N)
    b.step(t, qd, ts, tc)
    k = 0
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            k += 1
            b.step(t + k * 1e-3, qd, ts, tc)
        rates.append(N * steps / (time.perf_counter() - t0))
    return {"median": statistics.median(rates), "min": min(rates), "max": max(rates)}


def bench_batch_run(N: int, steps: int, repeats: int) -> float:
    """The compiled batch form's run(): module-steps/s over ``steps`` steps in one call (inputs made beforehand)."""
    rng = np.random.default_rng(N)
    cols = [np.asfortranarray(rng.uniform(-1.0, 1.0, (steps, N))) for _ in range(3)]
    t = np.asfortranarray(np.broadcast_to((np.arange(steps) * 1e-3)[:, None], (steps, N)))
    rates = []
    for _ in range(repeats):
        b = compiled.CompiledBatchFaultDetector([MODEL] * N, PARAMS)
        t0 = time.perf_counter()
        b.run(t, *cols, outputs=("e",))
        rates.append(N * steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def repeated(log: SampleLog, times: int) -> SampleLog:
    """``log`` ``times`` over, each copy later by the log's span (a long log without a long simulation)."""
    span = float(log.t.max() - log.t.min()) + 1e-3
    t = np.concatenate([log.t + k * span for k in range(times)])

    def rep(x: np.ndarray) -> np.ndarray:
        return np.tile(x, times)

    return SampleLog("<repeated>", t, rep(log.module), rep(log.q), rep(log.qd), rep(log.tau_cmd), rep(log.tau_s))


# the `mrr detect` runs timed: (name, engine, input format, output format, --jobs)
DETECT_RUNS = [
    ("pure Python, CSV to CSV, 1 process", "python", "csv", "csv", 1),
    ("pure Python, CSV to CSV, a worker per module", "python", "csv", "csv", 2),
    ("compiled, CSV to CSV", "compiled", "csv", "csv", 0),
    ("compiled, CSV to Parquet", "compiled", "csv", "parquet", 0),
    ("compiled, Parquet to Parquet", "compiled", "parquet", "parquet", 0),
]
# issue 25's targets, samples/s, process start-up included: CSV to CSV on the 600 000-sample log, Parquet to
# Parquet on the 6 000 000-sample one
TARGETS = {("compiled, CSV to CSV", 1): 1e6, ("compiled, Parquet to Parquet", 10): 3e6}


def bench_detect(duration: float, repeats: int, times: int = 1, runs: list[str] | None = None) -> dict[str, float]:
    """Fresh `mrr detect` processes over a two-module log (``times`` copies of ``duration`` seconds)."""
    robot = load_robot_config()
    log = synthesize_robot_log(robot, PrescribedMotion(duration=duration, velocity_noise=1e-3, torque_noise=1e-3))
    if times > 1:
        log = repeated(log, times)
    results: dict[str, float] = {"samples": len(log)}
    with tempfile.TemporaryDirectory() as tmp:
        inputs = {"csv": Path(tmp) / "log.csv", "parquet": Path(tmp) / "log.parquet"}
        for path in inputs.values():
            write_sample_log(path, log)
        results["file_mb"] = inputs["csv"].stat().st_size / 1e6
        results["parquet_mb"] = inputs["parquet"].stat().st_size / 1e6
        for name, engine, fin, fout, jobs in DETECT_RUNS:
            if runs is not None and name not in runs:
                continue
            walls = []
            out = Path(tmp) / f"r.{fout}"
            for _ in range(repeats):
                t0 = time.perf_counter()
                command = [sys.executable, "-m", "mrr_cli.main", "detect", "--samples", str(inputs[fin])]
                subprocess.run(
                    [*command, "--out", str(out), "--quiet", "--jobs", str(jobs), "--engine", engine],
                    check=True,
                    capture_output=True,
                    cwd=ROOT,
                )
                walls.append(time.perf_counter() - t0)
            results[f"{name} wall"] = statistics.median(walls)
            results[f"{name} rate"] = len(log) / statistics.median(walls)
            results[f"{name} out_mb"] = out.stat().st_size / 1e6
            print(f"  {name}: {statistics.median(walls):.2f} s", file=sys.stderr, flush=True)
    return results


def bench_detect_split(duration: float) -> dict[str, dict[str, float]]:
    """Where `mrr detect`'s time goes, per sample, measured in one process, with each engine."""
    from module_agent.offline import detect_log_to_csv
    from mrr_contract.config import load_detector_config
    from mrr_contract.logs import read_sample_log

    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    log = synthesize_robot_log(robot, PrescribedMotion(duration=duration, velocity_noise=1e-3, torque_noise=1e-3))
    out: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        write_sample_log(path, log)
        n = len(log)
        for engine in ("python", "compiled"):
            os.environ["MRR_ENGINE"] = engine
            compiled.warm_up()
            # warm: the second of two runs (the first touches fresh memory and loads what is imported lazily)
            times: dict[str, float] = {}
            for _ in range(2):
                t0 = time.perf_counter()
                log = read_sample_log(path)
                t1 = time.perf_counter()
                detect_log_to_csv(log, robot, cfg, Path(tmp) / "r.csv", jobs=1)
                t2 = time.perf_counter()
                detect_log_to_csv(log, robot, cfg, Path(tmp) / "r.parquet", jobs=1)
                t3 = time.perf_counter()
                times = {"read": (t1 - t0) / n * 1e6, "csv": (t2 - t1) / n * 1e6, "parquet": (t3 - t2) / n * 1e6}
            out[engine] = times
        os.environ.pop("MRR_ENGINE", None)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a shorter log (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"), help="markdown file to write")
    args = ap.parse_args()
    reps = 3 if args.quick else 15
    if not compiled.available():
        print(
            "the compiled engine cannot be imported: numba, a dependency of mrr-fdi, is missing (pip install numba)",
            file=sys.stderr,
        )
        return 2

    print("per-sample step ...", file=sys.stderr, flush=True)
    step = bench_step(20_000, reps)
    kernel_ns = bench_kernel(200_000, reps)
    print(f"  {step}, kernel {kernel_ns:.0f} ns", file=sys.stderr)
    print("batch ...", file=sys.stderr, flush=True)
    steps = 50 if args.quick else 200
    batch = {
        (kind.__name__, N): bench_batch(N, steps, reps, kind)
        for kind in (BatchFaultDetector, compiled.CompiledBatchFaultDetector)
        for N in (1000, 10_000)
    }
    batch_run = {N: bench_batch_run(N, steps, 3) for N in (1000, 10_000)}
    print(f"  {batch} {batch_run}", file=sys.stderr)
    print("mrr detect ...", file=sys.stderr, flush=True)
    det = bench_detect(30.0 if args.quick else 300.0, 1 if args.quick else 3)
    long_runs = [name for name, engine, *_ in DETECT_RUNS if engine == "compiled"]
    det_long = bench_detect(30.0 if args.quick else 300.0, 1 if args.quick else 3, times=10, runs=long_runs)
    split = bench_detect_split(30.0 if args.quick else 300.0)
    print(f"  {split}", file=sys.stderr)

    def batch_row(kind: str, N: int, target: float | None) -> str:
        r = batch[kind, N]
        goal = f">= {target / 1e6:.0f} M" if target else "-"
        ok = verdict(r["median"] >= target) if target else ""
        return (
            f"| `{kind}.step`, N = {N:,}, module-steps/s, median (min-max) | {r['median'] / 1e6:.1f} M "
            f"({r['min'] / 1e6:.1f}-{r['max'] / 1e6:.1f}) | {goal} | {ok} |"
        )

    def detect_rows(res: dict[str, float], times: int) -> list[str]:
        rows = []
        for name, *_ in DETECT_RUNS:
            if f"{name} wall" in res:
                rate = res[f"{name} rate"]
                target = TARGETS.get((name, times))
                goal = f">= {target:,.0f} | {verdict(rate >= target)}" if target else "- |"
                rows.append(
                    f"| {name} | {res[f'{name} wall']:.2f} s | {rate:,.0f} | {res[f'{name} out_mb']:.0f} MB | {goal} |"
                )
        return rows

    threads = compiled.threads()
    lines = [
        *header("Detector core and `mrr detect`", "bench_detector.py", args.quick),
        "Figures are medians over repeated runs on a shared two-core VM; expect +-15 % between runs. "
        "The compiled engine is numba's (a dependency of mrr-fdi: the default path), "
        f"its batch form on {threads} thread(s).",
        "",
        "### Detector core",
        "",
        "| what | measured | target | |",
        "|---|---|---|---|",
        f"| per-sample step `FaultDetector.step`, median (p10-p90) | {step['median_us']:.2f} us ({step['p10_us']:.2f}-{step['p90_us']:.2f}) | <= 4 us | {verdict(step['median_us'] <= 4.0)} |",
        f"| plain-float eq (4)-(34), same run, for reference | {step['plain_median_us']:.2f} us | - | |",
        f"| compiled kernel, one module through its log, per sample | {kernel_ns:.0f} ns | - | |",
        batch_row("BatchFaultDetector", 1000, 10e6),
        batch_row("BatchFaultDetector", 10_000, None),
        batch_row("CompiledBatchFaultDetector", 1000, None),
        batch_row("CompiledBatchFaultDetector", 10_000, 20e6),
        f"| `CompiledBatchFaultDetector.run`, {steps} steps in one call, N = 1,000 / 10,000 | "
        f"{batch_run[1000] / 1e6:.1f} M / {batch_run[10_000] / 1e6:.1f} M | - | |",
        "",
        "One detector's step is a chain of dependent operations (an `exp`, a division and a square root among them),",
        "so one module's log runs at the chain's latency, whatever the compiler; the batch form's detectors are",
        "independent, and the compiled one spreads them over the cores.",
        "",
        "### `mrr detect`",
        "",
        f"A two-module prescribed-motion log of {det['samples']:,} samples ({det['file_mb']:.0f} MB of CSV, "
        f"{det['parquet_mb']:.0f} MB of Parquet), timed as a fresh `mrr detect` process: interpreter start-up, "
        "reading, detection, writing the residual log.",
        "",
        "| run | wall time | samples/s | residual log | target | |",
        "|---|---|---|---|---|---|",
        *detect_rows(det, 1),
        "",
        f"The same log ten times over ({det_long['samples']:,} samples, {det_long['file_mb']:.0f} MB of CSV, "
        f"{det_long['parquet_mb']:.0f} MB of Parquet), where the start-up counts less:",
        "",
        "| run | wall time | samples/s | residual log | target | |",
        "|---|---|---|---|---|---|",
        *detect_rows(det_long, 10),
        "",
        "Where the time goes, per sample, in one process (the shorter log, warm):",
        "",
        "| engine | reading (CSV) | detection and the CSV residual log | detection and the Parquet residual log |",
        "|---|---|---|---|",
        *(
            f"| {engine} | {v['read']:.2f} us | {v['csv']:.2f} us | {v['parquet']:.2f} us |"
            for engine, v in split.items()
        ),
        "",
        "The start-up alone (the interpreter, numpy, pydantic and the configuration, numba and its cached kernels) is",
        "measured by `benchmarks/bench_startup.py`, below: at 1,000,000 samples/s the 600,000-sample log has 0.60 s",
        "in all.",
        "",
        "A CSV residual log is text: 11 values a row, %.15g, %d and %.9g. The compiled engine writes it with its own",
        "formatter (`module_agent._text_kernels`, printf's rounding exactly, byte for byte the pure path's file:",
        "`tests/module_agent/test_text_kernels.py`) on a thread per core, and runs the modules' detectors side by",
        "side on threads of one process; the pure engine formats with CPython's `%` (~2 us a row), spread over a",
        "worker process per module. Parquet keeps every digit and needs no text. With pyarrow the CSV sample log is",
        "read by its multithreaded reader (numpy's is the fallback).",
        "",
    ]
    publish(args.out, "detector", lines)
    print(f"written to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
