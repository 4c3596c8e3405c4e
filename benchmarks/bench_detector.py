"""Benchmarks of the detector core and of `mrr detect` (not a test: targets are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_detector.py [--quick]``). Writes
``docs/benchmarks.md`` with the machine, the date and the figures.

Measured:
- per-sample step cost of :class:`FaultDetector` (median of repeated runs), beside a
  plain-float implementation of the same equations (no validation, no inspection) in
  the same run, for reference;
- batch throughput of :class:`BatchFaultDetector` in module-steps per second, N = 1000
  and N = 10 000;
- `mrr detect` throughput in samples per second over a two-module log, as a user runs
  it (a fresh process: start-up, reading, detection, writing), with one process and
  with one worker per module.
"""

from __future__ import annotations

import argparse
import math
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
from module_agent.core import BatchFaultDetector, DetectorParams, FaultDetector, ModuleModel  # noqa: E402
from mrr_contract.config import load_robot_config  # noqa: E402
from mrr_contract.logs import write_sample_log  # noqa: E402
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


def bench_batch(N: int, steps: int, repeats: int) -> dict[str, float]:
    rng = np.random.default_rng(N)
    b = BatchFaultDetector([MODEL] * N, PARAMS)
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


def bench_detect(duration: float, repeats: int) -> dict[str, float]:
    robot = load_robot_config()
    log = synthesize_robot_log(robot, PrescribedMotion(duration=duration, velocity_noise=1e-3, torque_noise=1e-3))
    results: dict[str, float] = {"samples": len(log)}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        write_sample_log(path, log)
        results["file_mb"] = path.stat().st_size / 1e6
        for jobs in (1, 2):
            walls = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "mrr_cli.main",
                        "detect",
                        "--samples",
                        str(path),
                        "--out",
                        str(Path(tmp) / "r.csv"),
                        "--quiet",
                        "--jobs",
                        str(jobs),
                    ],
                    check=True,
                    capture_output=True,
                    cwd=ROOT,
                )
                walls.append(time.perf_counter() - t0)
            results[f"jobs{jobs}_wall_s"] = statistics.median(walls)
            results[f"jobs{jobs}_rate"] = len(log) / statistics.median(walls)
    return results


def bench_detect_split(duration: float) -> dict[str, float]:
    """Where `mrr detect`'s time goes, per sample, measured in one process."""
    from module_agent.factory import detector_maker
    from module_agent.replay import detect_rows
    from mrr_contract.config import load_detector_config
    from mrr_contract.logs import format_residual_rows, read_sample_log, write_residual_lines

    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    log = synthesize_robot_log(robot, PrescribedMotion(duration=duration, velocity_noise=1e-3, torque_noise=1e-3))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        write_sample_log(path, log)
        t0 = time.perf_counter()
        log = read_sample_log(path)
        t1 = time.perf_counter()
        all_rows = []
        for m in robot.modules:
            idx = log.rows_of(m.id)
            make = detector_maker(robot, cfg, m.id)
            rows, _ = detect_rows(make, m.id, log.t[idx], log.qd[idx], log.tau_s[idx], log.tau_cmd[idx])
            all_rows += rows
        t2 = time.perf_counter()
        lines = format_residual_rows(all_rows)
        t3 = time.perf_counter()
        write_residual_lines(Path(tmp) / "r.csv", lines)
        t4 = time.perf_counter()
    n = len(log)
    return {
        "read": (t1 - t0) / n * 1e6,
        "detect": (t2 - t1) / n * 1e6,
        "format": (t3 - t2) / n * 1e6,
        "write": (t4 - t3) / n * 1e6,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and a shorter log (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"), help="markdown file to write")
    args = ap.parse_args()
    reps = 3 if args.quick else 15

    print("per-sample step ...", file=sys.stderr, flush=True)
    step = bench_step(20_000, reps)
    print(f"  {step}", file=sys.stderr)
    print("batch ...", file=sys.stderr, flush=True)
    batch = {N: bench_batch(N, 50 if args.quick else 200, reps) for N in (1000, 10_000)}
    print(f"  {batch}", file=sys.stderr)
    print("mrr detect ...", file=sys.stderr, flush=True)
    det = bench_detect(30.0 if args.quick else 300.0, 1 if args.quick else 3)
    print(f"  {det}", file=sys.stderr)
    split = bench_detect_split(30.0 if args.quick else 300.0)
    print(f"  {split}", file=sys.stderr)

    lines = [
        *header("Detector core and `mrr detect`", "bench_detector.py", args.quick),
        "Figures are medians over repeated runs on a shared two-core VM; expect +-15 % between runs.",
        "",
        "### Detector core",
        "",
        "| what | measured | target | |",
        "|---|---|---|---|",
        f"| per-sample step `FaultDetector.step`, median (p10-p90) | {step['median_us']:.2f} us ({step['p10_us']:.2f}-{step['p90_us']:.2f}) | <= 4 us | {verdict(step['median_us'] <= 4.0)} |",
        f"| plain-float eq (4)-(34), same run, for reference | {step['plain_median_us']:.2f} us | - | |",
        f"| batch N = 1000, module-steps/s, median (min-max) | {batch[1000]['median'] / 1e6:.1f} M ({batch[1000]['min'] / 1e6:.1f}-{batch[1000]['max'] / 1e6:.1f}) | >= 10 M | {verdict(batch[1000]['median'] >= 10e6)} |",
        f"| batch N = 10 000, module-steps/s, median (min-max) | {batch[10_000]['median'] / 1e6:.1f} M ({batch[10_000]['min'] / 1e6:.1f}-{batch[10_000]['max'] / 1e6:.1f}) | >= 20 M | {verdict(batch[10_000]['median'] >= 20e6)} |",
        "",
        "### `mrr detect`",
        "",
        f"A two-module prescribed-motion log of {det['samples']:,} samples ({det['file_mb']:.0f} MB of CSV), "
        "timed as a fresh `mrr detect` process: interpreter start-up, reading, detection, writing the residual log.",
        "",
        "| processes | wall time | samples/s | target | |",
        "|---|---|---|---|---|",
        f"| 1 (`--jobs 1`) | {det['jobs1_wall_s']:.2f} s | {det['jobs1_rate']:,.0f} | >= 200 000 | {verdict(det['jobs1_rate'] >= 2e5)} |",
        f"| one worker per module (`--jobs 2`, the default for logs of >= 200 000 samples) | {det['jobs2_wall_s']:.2f} s | {det['jobs2_rate']:,.0f} | >= 200 000 | {verdict(det['jobs2_rate'] >= 2e5)} |",
        "",
        "Where the time goes, per sample, in one process (same log):",
        "",
        "| reading (numpy's C CSV reader, validation) | detector + collecting the row | formatting the CSV line | writing |",
        "|---|---|---|---|",
        f"| {split['read']:.2f} us | {split['detect']:.2f} us | {split['format']:.2f} us | {split['write']:.2f} us |",
        "",
        "Formatting is CPython's float-to-text conversion (10 values a row, %.9g) and cannot be vectorized with",
        "numpy; the modules are independent, so `--jobs` spreads detection and formatting over the cores, while",
        "reading, merging the modules' lines back into the input's order and writing stay in one process.",
        "",
    ]
    publish(args.out, "detector", lines)
    print(f"written to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
