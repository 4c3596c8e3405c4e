"""Detection and calibration over recorded sample logs (``mrr detect``, ``mrr calibrate``).

One detector per module, each fed only its own module's rows of the log, exactly as
the live agent is fed its own module's samples. Nothing here assumes the log came
from this project's simulator.
"""

from __future__ import annotations

import datetime as _dt
import math
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import (
    CalibrationRecord,
    DetectorConfig,
    DetectorSettings,
    ModuleCalibrationRecord,
    ModuleConfig,
    RobotConfig,
    check_detector_for_robot,
)
from mrr_contract.errors import ConfigError
from mrr_contract.logs import SampleLog, format_residual_rows, write_residual_lines

from .core import DetectorParams, FaultDetector, ModuleModel, calibrate_residual

__all__ = [
    "ModuleSummary",
    "auto_jobs",
    "build_detector",
    "calibrate_logs",
    "detect_log",
    "detect_log_to_csv",
    "detect_module",
    "detector_params",
    "module_model",
]

Progress = Callable[[str], None]
F64 = NDArray[np.float64]


def module_model(module: ModuleConfig) -> ModuleModel:
    """What a module's detector knows of its actuator, from its robot-file entry."""
    f = module.friction
    return ModuleModel(rotor_inertia=module.rotor_inertia, gear_ratio=module.gear_ratio, g1=f.g1, g2=f.g2)


def detector_params(settings: DetectorSettings, module: ModuleConfig, **overrides: object) -> DetectorParams:
    """Core parameters for one module; ``t_c`` and ``rho_c`` must be set (or overridden)."""
    values: dict[str, object] = {
        "theta_hat0": settings.initial_estimate(module),
        "alpha": settings.alpha,
        "beta": settings.beta,
        "Gamma": settings.gamma_matrix(),
        "sigma0": settings.sigma0,
        "M0": settings.M0,
        "epsilon": settings.epsilon,
        "t_c": settings.t_c,
        "rho_c": settings.rho_c,
        "threshold": settings.threshold,
        "max_abs_input": settings.max_abs_input,
    }
    values.update(overrides)
    if values["rho_c"] is None or (values["t_c"] is None and values["threshold"] == "dead_zone"):
        raise ConfigError("detector settings", [(f"modules.{module.id}", "t_c and rho_c must be set")])
    if values["t_c"] is None:
        values["t_c"] = 0.0
    return DetectorParams(**values)  # type: ignore[arg-type]


def build_detector(robot: RobotConfig, config: DetectorConfig, module_id: int) -> FaultDetector:
    """A ready detector for one module of ``robot``."""
    module = robot.module(module_id)
    return FaultDetector(module_model(module), detector_params(config.settings_for(module_id), module))


@dataclass(frozen=True)
class ModuleSummary:
    """Outcome of detection on one module of a log.

    Attributes:
        module: module id.
        samples: rows of this module.
        first_fault_time: time of the first flagged sample [s], or ``None``.
        fault_samples: number of flagged samples.
        max_abs_e: largest ``|e|`` over the log [Nm].
        max_abs_e_monitoring: largest ``|e|`` after ``t_c`` and before the first fault [Nm].
        t_c: convergence time used [s], from the module's first sample.
        rho_c: threshold after ``t_c`` [Nm].
        t_start: time of the module's first sample [s].
    """

    module: int
    samples: int
    first_fault_time: float | None
    fault_samples: int
    max_abs_e: float
    max_abs_e_monitoring: float
    t_c: float
    rho_c: float
    t_start: float


def _run_module(
    det: FaultDetector, module_id: int, t: list[float], qd: list[float], tau_s: list[float], tau_cmd: list[float]
) -> list[tuple[float, ...]]:
    step = det.step
    out: list[tuple[float, ...]] = []
    append = out.append
    for k in range(len(t)):
        flag = step(t[k], qd[k], tau_s[k], tau_cmd[k])
        th = det.theta_hat
        append((t[k], module_id, det.e, det.threshold, flag, det.tau_f, det.tau_f_hat, th[0], th[1], th[2], th[3]))
    return out


def detect_module(
    robot: RobotConfig, config: DetectorConfig, module_id: int, t: F64, qd: F64, tau_s: F64, tau_cmd: F64
) -> tuple[list[tuple[float, ...]], ModuleSummary]:
    """Run one module's detector over its samples (arrays in time order).

    Returns:
        One residual row per sample (columns of :data:`mrr_contract.logs.RESIDUAL_COLUMNS`)
        and the module's summary.
    """
    det = build_detector(robot, config, module_id)
    rows = _run_module(det, module_id, t.tolist(), qd.tolist(), tau_s.tolist(), tau_cmd.tolist())
    return rows, _summarize(module_id, rows, det.params)


def _check_modules(log: SampleLog, robot: RobotConfig) -> None:
    known = {m.id for m in robot.modules}
    unknown = [m for m in log.module_ids if m not in known]
    if unknown:
        raise ConfigError(
            f"robot {robot.name!r}",
            [
                (
                    "modules",
                    f"log {log.path} has module(s) {unknown} that the robot file does not define "
                    f"(it has {sorted(known)})",
                )
            ],
        )


def detect_log(
    log: SampleLog, robot: RobotConfig, config: DetectorConfig, progress: Progress | None = None
) -> tuple[list[tuple[float, ...]], list[ModuleSummary]]:
    """Run one detector per module over ``log``, in this process.

    Returns:
        The residual rows in the log's row order (columns of
        :data:`mrr_contract.logs.RESIDUAL_COLUMNS`) and one summary per module.

    Raises:
        ConfigError: a module of the log is not in ``robot``, or the detector settings
            do not cover it.
    """
    _check_modules(log, robot)
    check_detector_for_robot(config, robot, "detector settings")
    rows: list[tuple[float, ...] | None] = [None] * len(log)
    summaries = []
    for mid in log.module_ids:
        idx = log.rows_of(mid)
        res, summary = detect_module(robot, config, mid, log.t[idx], log.qd[idx], log.tau_s[idx], log.tau_cmd[idx])
        for i, r in zip(idx.tolist(), res, strict=True):
            rows[i] = r
        summaries.append(summary)
        if progress is not None:
            progress(f"module {mid}: {len(res)} samples done")
    return rows, summaries  # type: ignore[return-value]


def _module_lines(
    task: tuple[RobotConfig, DetectorConfig, int, F64, F64, F64, F64],
) -> tuple[int, list[str], ModuleSummary]:
    """Worker: detect one module and format its residual lines (runs in a spawned process when jobs > 1)."""
    robot, config, mid, t, qd, tau_s, tau_cmd = task
    rows, summary = detect_module(robot, config, mid, t, qd, tau_s, tau_cmd)
    return mid, format_residual_rows(rows), summary


def auto_jobs(samples: int, modules: int) -> int:
    """Worker processes worth starting: one per module up to the cores, for logs large enough to repay the start-up."""
    if samples < 200_000 or modules < 2:
        return 1
    return max(1, min(os.cpu_count() or 1, modules))


def detect_log_to_csv(
    log: SampleLog,
    robot: RobotConfig,
    config: DetectorConfig,
    out: str | Path,
    comments: list[str] | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
) -> list[ModuleSummary]:
    """Detect over ``log`` and write the residual log ``out`` (complete file or none).

    Modules are independent, so with ``jobs > 1`` they run in parallel in spawned
    worker processes (the detector and the CSV formatting, ~5 us a sample, are the
    cost; a log's modules spread over the cores).
    """
    _check_modules(log, robot)
    check_detector_for_robot(config, robot, "detector settings")
    ids = log.module_ids
    index = {mid: log.rows_of(mid) for mid in ids}
    tasks = [
        (robot, config, mid, log.t[idx], log.qd[idx], log.tau_s[idx], log.tau_cmd[idx]) for mid, idx in index.items()
    ]
    lines: list[str] = [""] * len(log)
    summaries: dict[int, ModuleSummary] = {}

    def collect(mid: int, module_lines: list[str], summary: ModuleSummary) -> None:
        for i, line in zip(index[mid].tolist(), module_lines, strict=True):
            lines[i] = line
        summaries[mid] = summary
        if progress is not None:
            progress(f"module {mid}: {summary.samples} samples done ({len(summaries)}/{len(ids)} modules)")

    if jobs > 1 and len(tasks) > 1:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx) as pool:
            for result in pool.map(_module_lines, tasks):
                collect(*result)
    else:
        for task in tasks:
            collect(*_module_lines(task))
    write_residual_lines(out, lines, comments)
    return [summaries[mid] for mid in ids]


def _summarize(module_id: int, res: list[tuple[float, ...]], params: DetectorParams) -> ModuleSummary:
    t0 = res[0][0]
    first = next((r[0] for r in res if r[4]), None)
    max_e = max(abs(r[2]) for r in res)
    t_mon = t0 + (params.t_c if params.threshold == "dead_zone" else 0.0)
    end = first if first is not None else math.inf
    mon = [abs(r[2]) for r in res if t_mon < r[0] < end]
    return ModuleSummary(
        module=module_id,
        samples=len(res),
        first_fault_time=first,
        fault_samples=sum(1 for r in res if r[4]),
        max_abs_e=max_e,
        max_abs_e_monitoring=max(mon) if mon else 0.0,
        t_c=params.t_c,
        rho_c=params.rho_c,
        t_start=t0,
    )


def calibrate_logs(
    logs: Sequence[SampleLog],
    robot: RobotConfig,
    base: DetectorConfig,
    initial_scales: Sequence[Sequence[float]] | None = None,
    margin: float = 1.5,
    time_margin: float = 1.2,
    steady_fraction: float = 0.25,
    settle_factor: float = 2.0,
    progress: Progress | None = None,
) -> DetectorConfig:
    """Determine each module's ``t_c`` and ``rho_c`` from fault-free logs (eq (53)).

    Each module's detector runs over each log once per initial estimate (the base
    config's own ``theta_hat(0)``, or each of ``initial_scales`` as factors of the
    robot file's friction); :func:`module_agent.core.calibrate_residual` turns the
    residuals into ``t_c`` and ``rho_c``.

    Returns:
        ``base`` with ``t_c`` and ``rho_c`` set for every module seen and a
        :class:`CalibrationRecord` stating the method and margins.
    """
    if not logs:
        raise ValueError("at least one fault-free log is needed")
    ids = sorted({m for log in logs for m in log.module_ids})
    for log in logs:
        _check_modules(log, robot)
    scales: list[Sequence[float] | None] = list(initial_scales) if initial_scales else [None]
    modules_out = {k: dict(v) for k, v in base.modules.items()}
    records: dict[int, ModuleCalibrationRecord] = {}
    for mid in ids:
        module = robot.module(mid)
        settings = base.settings_for(mid)
        runs = []
        for log in logs:
            idx = log.rows_of(mid)
            if idx.size < 2:
                continue
            for scale in scales:
                theta0 = settings.initial_estimate(module)
                if scale is not None:
                    b, c, fs, ft = (x * k for x, k in zip(module.friction.theta, scale, strict=True))
                    theta0 = (b, c, fs, ft)
                params = detector_params(
                    settings, module, theta_hat0=theta0, t_c=0.0, rho_c=math.inf, threshold="fixed"
                )
                det = FaultDetector(module_model(module), params)
                res = _run_module(
                    det,
                    mid,
                    log.t[idx].tolist(),
                    log.qd[idx].tolist(),
                    log.tau_s[idx].tolist(),
                    log.tau_cmd[idx].tolist(),
                )
                t0 = res[0][0]
                runs.append(([r[0] - t0 for r in res], [r[2] for r in res]))
        if not runs:
            continue
        cal = calibrate_residual(
            runs, margin=margin, time_margin=time_margin, steady_fraction=steady_fraction, settle_factor=settle_factor
        )
        over = modules_out.setdefault(mid, {})
        over["t_c"] = _round_up(cal.t_c)
        over["rho_c"] = _round_up(cal.rho_c)
        records[mid] = ModuleCalibrationRecord(
            t_settle=cal.t_settle,
            e_steady=cal.e_steady,
            e_after_tc=cal.e_after_tc,
            e_max=cal.e_max,
            runs=cal.runs,
            duration=cal.duration,
        )
        if progress is not None:
            progress(f"module {mid}: t_c = {over['t_c']:.4g} s, rho_c = {over['rho_c']:.4g} Nm from {cal.runs} run(s)")
    record = CalibrationRecord(
        method=(
            "fault-free runs; e_steady = max |e| over the last steady_fraction of each run; "
            "t_settle = first time after which |e| <= settle_factor * e_steady; "
            "t_c = time_margin * max t_settle; rho_c = margin * max |e| after t_c"
        ),
        margin=margin,
        time_margin=time_margin,
        steady_fraction=steady_fraction,
        settle_factor=settle_factor,
        sources=[log.path for log in logs] + [f"theta_hat0_scale={list(s)}" for s in (initial_scales or [])],
        created=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        modules=records,
    )
    return DetectorConfig(defaults=base.defaults, modules=modules_out, calibration=record)


def _round_up(x: float, digits: int = 4) -> float:
    """Round up to ``digits`` significant digits (keeps the calibrated bound a bound)."""
    if x <= 0.0 or not math.isfinite(x):
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return round(math.ceil(x / 10.0**e) * 10.0**e, -e)
