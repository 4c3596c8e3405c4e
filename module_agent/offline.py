"""Detection and calibration over recorded sample logs (``mrr detect``, ``mrr calibrate``).

One detector per module, each fed only its own module's rows of the log, exactly as
the live agent is fed its own module's samples. Nothing here assumes the log came
from this project's simulator.
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import (
    CalibrationRecord,
    DetectorConfig,
    DetectorSettings,
    HoldoutRecord,
    ModuleCalibrationRecord,
    RobotConfig,
    check_detector_for_robot,
)
from mrr_contract.errors import CalibrationError, ConfigError, LogFormatError, RejectedSampleError, SampleError
from mrr_contract.logs import (
    RESIDUAL_COLUMNS,
    SampleLog,
    is_parquet,
    line_of_row,
    row_at,
    write_residual_lines,
    write_residual_table,
)

from . import compiled
from .compiled import batch_detector, run_detector_arrays
from .core import (
    Detector,
    DetectorParams,
    FaultDetector,
    ModuleModel,
    calibrate_residual,
)
from .factory import PER_MODULE, detector_class, detector_maker, detector_params, module_model
from .replay import ModuleSummary, ReplayTask, detect_and_format, detect_rows, detect_table

__all__ = [
    "HOLDOUT_WARNING",
    "ModuleSummary",
    "auto_jobs",
    "calibrate_logs",
    "detect_log",
    "detect_log_to_csv",
    "detect_module",
    "holdout_figures",
    "start_workers",
]

Progress = Callable[[str], None]
_Lines = tuple[int, list[str], ModuleSummary]
F64 = NDArray[np.float64]
# a module's detector inputs, the log's columns
_INPUTS = ("t", "qd", "tau_s", "tau_cmd")
# runs of one length from which calibration steps them in the batch form: below, one by one is faster
# (measured here: a batch step costs ~47 us for any N from 6 to 64, a per-sample step and its row ~2.5 us)
BATCH_FROM = 24


def detect_module(
    robot: RobotConfig, config: DetectorConfig, module_id: int, t: F64, qd: F64, tau_s: F64, tau_cmd: F64
) -> tuple[list[tuple[float, ...]], ModuleSummary]:
    """Run one module's detector over its samples (arrays in time order).

    Returns:
        One residual row per sample (columns of :data:`mrr_contract.logs.RESIDUAL_COLUMNS`)
        and the module's summary.
    """
    return detect_rows(detector_maker(robot, config, module_id), module_id, t, qd, tau_s, tau_cmd)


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


def _check_ranges(log: SampleLog, config: DetectorConfig) -> None:
    """Refuse, with its line, a sample beyond its module's ``max_abs_input`` (before any detection)."""
    for mid, idx in log.module_rows.items():
        lim = config.settings_for(mid).max_abs_input
        for name in ("qd", "tau_s", "tau_cmd"):
            x = getattr(log, name)[idx]
            bad = np.flatnonzero(np.abs(x) > lim)
            if bad.size:
                row = row_at(idx, int(bad[0]))
                raise LogFormatError(
                    log.path,
                    line_of_row(log.path, row),
                    f"module {mid}: column {name!r} is {float(x[bad[0]])!r}, beyond max_abs_input = {lim:g}",
                )


def _rejected(log: SampleLog, idx: slice | NDArray[np.intp], exc: RejectedSampleError) -> LogFormatError:
    row = row_at(idx, exc.index)
    return LogFormatError(log.path, line_of_row(log.path, row), f"module {exc.module}: {exc.reason}")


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
    _check_ranges(log, config)
    rows: list[tuple[float, ...] | None] = [None] * len(log)
    summaries = []
    for mid in log.module_ids:
        idx = log.rows_of(mid)
        try:
            res, summary = detect_module(robot, config, mid, log.t[idx], log.qd[idx], log.tau_s[idx], log.tau_cmd[idx])
        except RejectedSampleError as exc:
            raise _rejected(log, idx, exc) from None
        for i, r in zip(idx.tolist(), res, strict=True):
            rows[i] = r
        summaries.append(summary)
        if progress is not None:
            progress(f"module {mid}: {len(res)} samples done")
    return rows, summaries  # type: ignore[return-value]


def auto_jobs(samples: int, modules: int) -> int:
    """Worker processes worth starting: one per module up to the cores, for logs large enough to repay the start-up."""
    if samples < 200_000 or modules < 2:
        return 1
    return max(1, min(os.cpu_count() or 1, modules))


def start_workers(jobs: int) -> ProcessPoolExecutor:
    """``jobs - 1`` spawned worker processes (never fork: the caller may hold threads or sessions)."""
    pool = ProcessPoolExecutor(max_workers=max(1, jobs - 1), mp_context=multiprocessing.get_context("spawn"))
    for _ in range(max(1, jobs - 1)):
        pool.submit(int)  # start each worker now; it imports the core while the caller reads
    return pool


def detect_log_to_csv(
    log: SampleLog,
    robot: RobotConfig,
    config: DetectorConfig,
    out: str | Path | None,
    comments: list[str] | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
    pool: ProcessPoolExecutor | None = None,
) -> list[ModuleSummary]:
    """Detect over ``log`` and write the residual log ``out``, CSV or Parquet by its name (complete file or none);
    ``out=None``: the summaries alone, no file.

    Modules are independent. With the compiled engine (:func:`module_agent.compiled.available`) one
    process writes every module's outputs into one table in place, the modules side by side on
    threads, and the table goes to the file as Parquet or as CSV text from the compiled writer
    (:func:`~module_agent.compiled.residual_csv`, ~80 ns a value), whatever ``jobs``. On the pure
    engine a Parquet log is written the same way, one module after another; for a CSV with
    ``jobs > 1`` this process takes the first module and ``jobs - 1`` spawned workers the others,
    each formatting its own modules' lines with Python's ``%`` (~2 us a sample, the cost).
    ``pool``, from :func:`start_workers`, lets the workers start while the log is still being read.
    """
    _check_modules(log, robot)
    check_detector_for_robot(config, robot, "detector settings")
    _check_ranges(log, config)
    ids = log.module_ids
    index = log.module_rows  # slices where the modules take turns: the tasks' columns are views then
    tasks: list[ReplayTask] = [
        (detector_maker(robot, config, mid), mid, log.t[idx], log.qd[idx], log.tau_s[idx], log.tau_cmd[idx])
        for mid, idx in index.items()
    ]
    summaries: dict[int, ModuleSummary] = {}
    csv_text = compiled.csv_writer()
    if out is None or is_parquet(out) or csv_text is not None:
        # every module in this process, each writing its columns of one table in place (no table of its own: on a
        # VM the first touch of fresh memory costs ~1.3 s a GB), the compiled ones side by side on threads (the
        # kernel releases the GIL); the compiled CSV writer formats the table on threads too
        table = np.empty((len(RESIDUAL_COLUMNS) + 1, len(log)))

        def one(task: ReplayTask) -> ModuleSummary:
            make, mid, t, qd, tau_s, tau_cmd = task
            try:
                return detect_table(make, mid, t, qd, tau_s, tau_cmd, into=table, rows=index[mid])[1]
            except RejectedSampleError as exc:
                raise _rejected(log, index[mid], exc) from None

        side_by_side = compiled.available() and len(tasks) > 1
        with ThreadPoolExecutor(max_workers=min(len(tasks), compiled.threads()) if side_by_side else 1) as threads:
            for task, summary in zip(tasks, threads.map(one, tasks), strict=True):
                summaries[task[1]] = summary
                if progress is not None:
                    progress(f"module {task[1]}: {summary.samples} samples done ({len(summaries)}/{len(ids)} modules)")
        if out is not None:
            write_residual_table(out, table[: len(RESIDUAL_COLUMNS)], comments, csv_text)
        return [summaries[mid] for mid in ids]
    lines = np.empty(len(log), dtype=object)

    def collect(mid: int, module_lines: list[str], summary: ModuleSummary) -> None:
        lines[index[mid]] = module_lines
        summaries[mid] = summary
        if progress is not None:
            progress(f"module {mid}: {summary.samples} samples done ({len(summaries)}/{len(ids)} modules)")

    def guarded(result: Callable[[], _Lines], mid: int) -> _Lines:
        try:
            return result()
        except RejectedSampleError as exc:
            raise _rejected(log, index[mid], exc) from None

    run = detect_and_format
    if jobs > 1 and len(tasks) > 1:
        own = pool is None
        workers = pool if pool is not None else start_workers(min(jobs, len(tasks)))
        try:
            futures = [workers.submit(run, task) for task in tasks[1:]]
            collect(*guarded(functools.partial(run, tasks[0]), tasks[0][1]))
            for task, future in zip(tasks[1:], futures, strict=True):
                collect(*guarded(future.result, task[1]))
        finally:
            if own:
                workers.shutdown()
    else:
        for task in tasks:
            collect(*guarded(functools.partial(run, task), task[1]))
    write_residual_lines(out, lines.tolist(), comments)
    return [summaries[mid] for mid in ids]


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
    initial_draws: int = 0,
    initial_spread: float = 0.3,
    seed: int = 0,
    tail_hours: float | None = None,
) -> DetectorConfig:
    """Determine each module's ``t_c`` and ``rho_c`` from fault-free logs (eq (53)).

    Each module's detector runs over each log once per initial estimate: each of
    ``initial_scales`` (factors of the robot file's friction), or without them the base config's
    own ``theta_hat(0)``; and ``initial_draws`` more, each factor drawn uniformly in
    ``1 +- initial_spread`` (seeded by ``seed``). :func:`module_agent.core.calibrate_residual`
    turns the residuals into ``t_c`` and ``rho_c``. Many estimates over equally long logs step
    together in the batch form.

    Returns:
        ``base`` with ``t_c`` and ``rho_c`` set for every module of ``robot`` and a
        :class:`CalibrationRecord` stating the method and margins.

    Raises:
        CalibrationError: a module of ``robot`` has fewer than 2 samples in every log, or its
            residual gives no threshold. No earlier ``t_c``/``rho_c`` is ever carried over.
        LogFormatError: a log holds a sample the detector refuses (with its line).
    """
    if not logs:
        raise CalibrationError("at least one fault-free log is needed")
    for log in logs:
        _check_modules(log, robot)
        _check_ranges(log, base)
    ids = [m.id for m in robot.modules]
    short = [mid for mid in ids if all(log.rows_of(mid).size < 2 for log in logs)]
    if short:
        raise CalibrationError(
            f"no fault-free data for module(s) {short} of robot {robot.name!r} (each needs at least 2 samples "
            f"in one log); logs: {', '.join(log.path for log in logs)}"
        )
    if initial_draws < 0 or not 0.0 <= initial_spread < 1.0:
        raise CalibrationError(
            f"initial_draws {initial_draws} must be >= 0 and initial_spread {initial_spread} in [0, 1)"
        )
    drawn = np.random.default_rng(seed).uniform(1.0 - initial_spread, 1.0 + initial_spread, (initial_draws, 4))
    # the given factors, else the base config's own theta_hat(0); then the drawn ones
    given: list[Sequence[float] | None] = list(initial_scales) if initial_scales else [None]
    scales = given + drawn.tolist()
    runs_by_module: dict[int, list[tuple[F64, F64]]] = {}
    for mid in ids:
        module = robot.module(mid)
        settings = base.settings_for(mid)
        if settings.detector not in PER_MODULE:
            raise CalibrationError(
                f"module {mid}: the {settings.detector!r} detector needs the whole chain: `mrr calibrate` takes it "
                "with the sim extra installed (experiments.momentum)"
            )
        params = []
        for scale in scales:
            theta0 = settings.initial_estimate(module)
            if scale is not None:
                b, c, fs, ft = (x * k for x, k in zip(module.friction.theta, scale, strict=True))
                theta0 = (b, c, fs, ft)
            params.append(
                detector_params(settings, module, theta_hat0=theta0, t_c=0.0, rho_c=math.inf, threshold="fixed")
            )
        runs_by_module[mid] = _fault_free_residuals(logs, mid, module_model(module), params, detector_class(settings))
    sources = (
        [log.path for log in logs]
        + [f"theta_hat0_scale={list(s)}" for s in (initial_scales or [])]
        + (
            [f"theta_hat0_scale drawn {initial_draws} times uniformly in 1 +- {initial_spread:g}, seed {seed}"]
            if initial_draws
            else []
        )
    )
    return calibrate_runs(
        runs_by_module,
        base,
        sources,
        margin,
        time_margin,
        steady_fraction,
        settle_factor,
        progress=progress,
        tail_hours=tail_hours,
    )


def _floor(settings: DetectorSettings) -> float:
    """A detector's own least ``rho_c`` [Nm]: eq (30)'s bound may cover the whole error, and ``rho_c`` is then its
    noise floor, the dead zone's ``epsilon``; the others' ``|e|`` is never 0 and needs none."""
    return settings.epsilon if settings.detector == "bounded" else 0.0


def calibrate_runs(
    runs_by_module: dict[int, list[tuple[F64, F64]]],
    base: DetectorConfig,
    sources: Sequence[str],
    margin: float = 1.5,
    time_margin: float = 1.2,
    steady_fraction: float = 0.25,
    settle_factor: float = 2.0,
    progress: Progress | None = None,
    floor: float | None = None,
    tail_hours: float | None = None,
) -> DetectorConfig:
    """``base`` with each module's ``t_c`` and ``rho_c`` from its fault-free runs ``(t - t0, |e| - b)``.

    ``tail_hours``: ``rho_c`` from a tail model of the runs' 1-s maxima for this return period [h] instead of
    ``margin`` on their maximum (:func:`module_agent.core.calibrate_residual`).

    ``floor``: the least ``rho_c`` of every module, whatever its detector [Nm]; ``None``: each detector's own
    (``bounded``: the dead zone's ``epsilon``, whose computed bound may cover the whole error; the others none).

    What :func:`calibrate_logs` and the chain's observer (:mod:`experiments.momentum`) share: the
    eq (53) calibration of :func:`module_agent.core.calibrate_residual` per module, rounded up, and
    the record of how (``sources``: where the runs came from).

    Raises:
        CalibrationError: a module's runs give no threshold.
    """
    modules_out = {k: dict(v) for k, v in base.modules.items()}
    records: dict[int, ModuleCalibrationRecord] = {}
    for mid, runs in sorted(runs_by_module.items()):
        try:
            cal = calibrate_residual(
                runs,
                margin=margin,
                time_margin=time_margin,
                steady_fraction=steady_fraction,
                settle_factor=settle_factor,
                fixed=base.settings_for(mid).threshold == "fixed",
                floor=_floor(base.settings_for(mid)) if floor is None else floor,
                tail_hours=tail_hours,
            )
        except ValueError as exc:
            raise CalibrationError(f"module {mid}: {exc}") from None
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
            gumbel=list(cal.gumbel) if cal.gumbel is not None else None,
            blocks=cal.blocks or None,
        )
        if progress is not None:
            progress(f"module {mid}: t_c = {over['t_c']:.4g} s, rho_c = {over['rho_c']:.4g} Nm from {cal.runs} run(s)")
    record = CalibrationRecord(
        method=(
            "fault-free runs; e_steady = max |e| over the last steady_fraction of each run; "
            "t_settle = first time after which |e| <= settle_factor * e_steady; "
            "t_c = time_margin * max t_settle (0 for a fixed threshold); "
            + (
                "rho_c = margin * max (|e| - b) after t_c, "
                if tail_hours is None
                else f"rho_c = the level a 1-s maximum of |e| - b after t_c passes once in {tail_hours:g} h, on a "
                "Gumbel law fitted by L-moments (never below the maximum seen), "
            )
            + "b the threshold's computed part (eq (30)'s bound, else 0)"
        ),
        margin=margin,
        tail_hours=tail_hours,
        time_margin=time_margin,
        steady_fraction=steady_fraction,
        settle_factor=settle_factor,
        sources=list(sources),
        created=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        modules=records,
    )
    return DetectorConfig(defaults=base.defaults, modules=modules_out, calibration=record)


def _fault_free_residuals(
    logs: Sequence[SampleLog],
    mid: int,
    model: ModuleModel,
    params: Sequence[DetectorParams],
    make: Callable[[ModuleModel, DetectorParams], Detector] = FaultDetector,
) -> list[tuple[F64, F64]]:
    """``(t - t0, |e| - b)`` of module ``mid`` over every log, once per parameter set (initial estimate).

    ``|e| - b`` is what ``rho_c`` must cover, ``b`` the part of the threshold the detector computes
    (eq (30)'s bound; 0 for most). From :data:`BATCH_FROM` runs of one length on, the paper's detector
    and its variants step together in one :class:`BatchFaultDetector` (held equal to the per-sample
    form by a test); fewer run one by one, which is faster. A sample the batch refuses is found again
    by the per-sample form, which names its line.
    """
    runs = [(log, idx, p) for log in logs if (idx := log.rows_of(mid)).size >= 2 for p in params]

    def one(j: int) -> tuple[F64, F64]:
        log, idx, p = runs[j]
        det = make(model, p)
        cols = [getattr(log, n)[idx] for n in _INPUTS]
        cover = np.empty(idx.size)
        # the compiled kernel where it runs (numba, the default), the detector's own step from a refused sample on
        fast = run_detector_arrays(det, *cols)
        k0 = 0
        if fast is not None:
            out, k0 = fast
            cover[:k0] = np.abs(out[0, :k0]) - out[9, :k0]
        t, qd, tau_s, tau_cmd = (c[k0:].tolist() for c in cols)
        for k in range(len(t)):
            try:
                det.step(t[k], qd[k], tau_s[k], tau_cmd[k])
            except SampleError as exc:
                raise _rejected(log, idx, RejectedSampleError(k0 + k, mid, str(exc))) from None
            cover[k0 + k] = abs(det.e) - det.bound
        t0 = log.t[idx]
        return t0 - t0[0], np.maximum(cover, 0.0)

    by_length: dict[int, list[int]] = {}
    for j, (_, idx, _) in enumerate(runs):
        by_length.setdefault(int(idx.size), []).append(j)
    out: dict[int, tuple[F64, F64]] = {}
    for members in by_length.values():
        if len(members) < BATCH_FROM or make is not FaultDetector:
            out.update((j, one(j)) for j in members)
            continue
        cols = [np.column_stack([getattr(runs[j][0], name)[runs[j][1]] for j in members]) for name in _INPUTS]
        batch = batch_detector([model] * len(members), [runs[j][2] for j in members])
        try:
            out_b = batch.run(*cols, outputs=("e", "bound"))
        except SampleError as exc:
            for j in members:
                one(j)  # raises, naming the refused sample's line
            raise CalibrationError(
                f"module {mid}: the batch form refused a sample the per-sample form takes: {exc}"
            ) from None
        cover = np.maximum(np.abs(out_b["e"]) - out_b["bound"], 0.0)
        for c, j in enumerate(members):
            t = cols[0][:, c]
            out[j] = (t - t[0], cover[:, c])
    return [out[j] for j in range(len(runs))]


# a held-out log whose (|e| - b) comes within 10 % of rho_c after t_c is worth a warning: the calibration
# data did not cover the motion well enough to trust the margin
HOLDOUT_WARNING = 0.9


def holdout_figures(
    results: Sequence[tuple[Sequence[tuple[float, ...]], Sequence[ModuleSummary]]],
) -> dict[int, HoldoutRecord]:
    """Per module, a calibrated detector's flags and margin over fault-free logs it was not calibrated on.

    Args:
        results: per held-out log, its residual rows (``RESIDUAL_COLUMNS``) and summaries, as
            :func:`detect_log` gives them.

    Returns:
        Per module: the logs, the flags raised (rising edges), and the largest ``(|e| - b) / rho_c`` after
        ``t_c``, where ``b = threshold - rho_c`` is the part of the threshold the detector computes.
    """
    runs: dict[int, int] = {}
    alarms: dict[int, int] = {}
    used: dict[int, float] = {}
    for rows, summaries in results:
        cols = np.asarray(rows, dtype=np.float64)
        for s in summaries:
            sel = cols[cols[:, 1] == s.module]
            t, e, thr, flag = sel[:, 0], sel[:, 2], sel[:, 3], sel[:, 4].astype(bool)
            rising = flag & ~np.concatenate([[False], flag[:-1]])
            after = t > s.t_start + s.t_c
            cover = (np.abs(e[after]) - (thr[after] - s.rho_c)) / s.rho_c
            runs[s.module] = runs.get(s.module, 0) + 1
            alarms[s.module] = alarms.get(s.module, 0) + int(rising.sum())
            used[s.module] = max(used.get(s.module, 0.0), float(cover.max(initial=0.0)))
    return {
        m: HoldoutRecord(runs=runs[m], false_alarms=alarms[m], margin_used=_round_up(used[m])) for m in sorted(runs)
    }


def _round_up(x: float, digits: int = 4) -> float:
    """Round up to ``digits`` significant digits (keeps the calibrated bound a bound)."""
    if x <= 0.0 or not math.isfinite(x):
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return round(math.ceil(x / 10.0**e) * 10.0**e, -e)
