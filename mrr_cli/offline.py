"""Offline commands over recorded logs: ``mrr detect``, ``mrr calibrate``, ``mrr synth``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from dataclasses import asdict
from typing import Any

from .args import (
    UsageError,
    above_one,
    additive_fault,
    at_least_one,
    fraction,
    jobs,
    nonnegative,
    nonnegative_int,
    out_file,
    positive,
    print_table,
    progress,
    scale4,
    spread,
    warn_about,
)

__all__ = ["register"]


def _file_size(path: str) -> float:
    try:
        return float(os.path.getsize(path))
    except OSError:
        return 0.0


def _chain_level(config: Any, robot: Any) -> bool:
    """Whether the settings choose the chain's momentum observer (offline, the sim extra's) for any module."""
    return any(config.settings_for(m.id).detector == "momentum" for m in robot.modules)


def _momentum() -> Any:
    try:
        from experiments import momentum
    except ImportError as exc:  # pinocchio: the sim extra
        raise UsageError(f"the momentum observer needs the chain's model: pip install 'mrr-fdi[sim]' ({exc})") from None
    return momentum


def _detect_rows(log: Any, robot: Any, config: Any) -> tuple[list[tuple[float, ...]], list[Any]]:
    """Residual rows and summaries of ``log``, per module's detector, or by the chain's observer."""
    from module_agent.offline import detect_log

    if _chain_level(config, robot):
        rows: list[tuple[float, ...]]
        rows, summaries = _momentum().momentum_rows(log, robot, config)
        return rows, summaries
    return detect_log(log, robot, config)


def add_engine(p: argparse.ArgumentParser) -> None:
    """``--engine``: the compiled detector or the pure-Python one."""
    p.add_argument(
        "--engine",
        choices=("auto", "compiled", "python"),
        default="auto",
        help="the detector's code: compiled with numba (the default), or pure Python; auto takes compiled when "
        "numba is installed (MRR_ENGINE=python in the environment does the same as --engine python)",
    )


def use_engine(args: argparse.Namespace) -> str:
    """Apply ``--engine`` (through ``MRR_ENGINE``, which spawned workers inherit); the engine that will run.

    Raises:
        UsageError: ``--engine compiled`` without numba.
    """
    from module_agent import compiled

    if args.engine == "python":
        os.environ["MRR_ENGINE"] = "python"
    elif args.engine == "compiled":
        os.environ.pop("MRR_ENGINE", None)
        if compiled.engine() != "compiled":
            raise UsageError("--engine compiled needs numba, which mrr-fdi depends on: pip install numba")
    return compiled.engine()


def _cmd_detect(args: argparse.Namespace) -> int:
    from module_agent.offline import auto_jobs, detect_log_to_csv, start_workers
    from mrr_contract.config import load_detector_config, load_robot_config
    from mrr_contract.logs import is_parquet, read_sample_log, write_residual_log

    engine = use_engine(args)
    robot = load_robot_config(args.robot)
    config = load_detector_config(args.detector, robot=robot)
    t0 = time.perf_counter()
    comments = [
        f"mrr detect over {args.samples}",
        f"robot: {args.robot or 'paper two-link (default)'}; "
        f"detector: {args.detector or 'configs/detectors/paper_two_link.yaml (default)'}",
    ]
    if _chain_level(config, robot):
        log = read_sample_log(args.samples, robot)
        warn_about("detect", [log])
        t1 = time.perf_counter()
        rows, summaries = _detect_rows(log, robot, config)
        if args.out is not None:
            write_residual_log(args.out, rows, comments)
        return _report_detect(args, log, summaries, t0, t1, 1, "python", robot)
    # on the pure engine, for a CSV to write (Python's formatting is the cost), a log of >= ~200 000 rows (~14 MB
    # of CSV) gets one worker per module; start them while reading. Anything else is one process, on threads
    # (detect_log_to_csv)
    pool = None
    csv_out = args.out is not None and not is_parquet(args.out)
    spread = csv_out and engine == "python"
    if spread and (args.jobs > 1 or (args.jobs == 0 and _file_size(args.samples) > 14e6)):
        pool = start_workers(args.jobs or (os.cpu_count() or 1))
    warming = None
    if engine == "compiled":
        from module_agent.compiled import warm_up

        # the kernel loads from numba's cache while the log is read
        warming = threading.Thread(target=warm_up, args=(csv_out,), name="mrr-warm-up", daemon=True)
        warming.start()
    try:
        log = read_sample_log(args.samples, robot)
        warn_about("detect", [log])
        if warming is not None:
            warming.join()
        t1 = time.perf_counter()
        n_jobs = (args.jobs or auto_jobs(len(log), len(log.module_ids))) if spread else 1
        summaries = detect_log_to_csv(
            log,
            robot,
            config,
            args.out,
            comments,
            jobs=n_jobs,
            progress=progress(args.quiet or args.json),
            pool=pool if n_jobs > 1 else None,
        )
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return _report_detect(args, log, summaries, t0, t1, n_jobs, engine, robot)


def _roles(summaries: list[Any], robot: Any) -> dict[int, int | None]:
    """Each flagged module's role as the supervisor would assign it (:func:`supervisor.attribution.attribute`):
    the module it is consequential of, or ``None`` when primary; the chain in the robot file's order."""
    from supervisor.attribution import AttributionRule, attribute

    rule = AttributionRule()
    alarms = [
        rule.alarm(s.module, s.first_fault_time, s.diagnosis, s.longest_flag)
        for s in summaries
        if s.first_fault_time is not None
    ]
    return attribute(alarms, rule, [m.id for m in robot.modules])


def _report_detect(
    args: argparse.Namespace, log: Any, summaries: list[Any], t0: float, t1: float, jobs: int, engine: str, robot: Any
) -> int:
    t2 = time.perf_counter()
    roles = _roles(summaries, robot)
    if args.json:
        out = []
        for s in summaries:
            record = asdict(s)
            if s.module in roles:
                record["consequential_of"] = roles[s.module]
            out.append(record)
        print(json.dumps(out, indent=2))
        return 0
    print(
        f"{len(log)} samples of {len(summaries)} module(s) from {args.samples}"
        + (f" -> {args.out}" if args.out else "")
    )
    print_table(
        [
            "module",
            "samples",
            "t_c [s]",
            "rho_c [Nm]",
            "max|e| after t_c* [Nm]",
            "max|e|/threshold*",
            "max|e| [Nm]",
            "first fault [s]",
        ],
        [
            [
                s.module,
                s.samples,
                f"{s.t_c:.4g}",
                f"{s.rho_c:.4g}",
                f"{s.max_abs_e_monitoring:.4g}",
                f"{s.max_threshold_used:.3f}",
                f"{s.max_abs_e:.4g}",
                f"{s.first_fault_time:.3f}" if s.first_fault_time is not None else "none",
            ]
            for s in summaries
        ],
    )
    print("* before the module's first flagged sample")
    faulty = [s.module for s in summaries if s.first_fault_time is not None]
    print(f"fault flagged on module(s) {faulty}" if faulty else "no fault flagged")
    for s in summaries:
        if s.first_fault_time is not None:
            of = roles.get(s.module)
            role = "primary" if of is None else f"consequential of module {of}"
            print(f"module {s.module}: {role}; {describe_diagnosis(s.diagnosis, s.first_fault_time)}")
            if s.diagnosis_note:
                print(f"  note: {s.diagnosis_note}")
    if not args.quiet:
        print(
            f"read {t1 - t0:.2f} s, detect{' and write' if args.out else ''} {t2 - t1:.2f} s ({jobs} process(es), "
            f"{engine} detector): {len(log) / (t2 - t0):,.0f} samples/s",
            file=sys.stderr,
        )
    return 0


def describe_diagnosis(d: Any, flagged: float) -> str:
    """The summary's line for a flagged module (``d`` a ``Diagnosis``, or ``None`` when the log was too short)."""
    from mrr_contract.wire import describe_diagnosis as describe

    if d is None:
        return f"flagged at {flagged:.3f} s; too early in the log for a diagnosis (it needs 0.6 s before the flag)"
    return describe(d, flagged)


def _split(samples: list[str], holdout: int | None, explicit: list[str]) -> tuple[list[str], list[str]]:
    """The logs to calibrate on and those kept out: the ``explicit`` ones, or the last ``holdout`` of ``samples``
    (default: a quarter of them, at least one once there are two)."""
    if explicit:
        return samples, explicit
    k = holdout if holdout is not None else (max(1, len(samples) // 4) if len(samples) >= 2 else 0)
    if k >= len(samples):
        raise UsageError(f"--holdout {k}: keeps all {len(samples)} log(s) out, none left to calibrate on")
    return samples[: len(samples) - k], samples[len(samples) - k :]


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from module_agent.offline import HOLDOUT_WARNING, calibrate_logs, holdout_figures
    from mrr_contract.config import (
        default_config_path,
        detector_config_from_text,
        dump_detector_config,
        load_detector_config,
        load_robot_config,
    )
    from mrr_contract.logs import atomic_write_text, read_sample_log

    use_engine(args)
    robot = load_robot_config(args.robot)
    # the uncalibrated settings by default: calibration never starts from earlier t_c / rho_c
    base = load_detector_config(args.detector or default_config_path("detectors/paper_settings.yaml"))
    on, out = _split(args.samples, args.holdout, args.holdout_samples or [])
    logs = [read_sample_log(p, robot) for p in on]
    warn_about("calibrate", logs)
    margins = {
        "margin": args.margin,
        "time_margin": args.time_margin,
        "steady_fraction": args.steady_fraction,
        "settle_factor": args.settle_factor,
        "progress": progress(args.quiet),
        "tail_hours": args.tail_hours,
    }
    if _chain_level(base, robot):
        cfg = _momentum().calibrate_momentum(logs, robot, base, **margins)
    else:
        cfg = calibrate_logs(
            logs,
            robot,
            base,
            initial_scales=args.initial_scale,
            initial_draws=args.initial_draws,
            initial_spread=args.initial_spread,
            seed=args.seed,
            **margins,
        )
    assert cfg.calibration is not None
    # the calibrated detector on the fault-free logs it did not see
    held = holdout_figures([_detect_rows(read_sample_log(p, robot), robot, cfg) for p in out])
    cfg = cfg.model_copy(
        update={"calibration": cfg.calibration.model_copy(update={"holdout_sources": list(out), "holdout": held})}
    )
    header = [
        "Detector settings calibrated by `mrr calibrate` from fault-free logs.",
        (
            f"Safety margin: rho_c = {args.margin} x the largest |e| after t_c in any run; "
            if args.tail_hours is None
            else f"Tail model: rho_c = the level a 1-s maximum of |e| after t_c passes once in {args.tail_hours:g} h "
            "(a Gumbel law fitted to the runs' 1-s maxima); "
        )
        + f"t_c = {args.time_margin} x the latest settling time",
        f"(settled: |e| stays below {args.settle_factor} x its level over the last {args.steady_fraction} of the run).",
    ]
    if held:
        header.append(f"Held out: {len(out)} fault-free log(s) the calibration did not see; on them, per module:")
        header += [
            f"  module {m}: {h.false_alarms} false alarm(s); largest |e| after t_c = {h.margin_used:.3g} rho_c"
            for m, h in held.items()
        ]
    else:
        header.append("Held out: nothing (give several fault-free logs: the last quarter is kept out).")
    header.append("Command: mrr " + " ".join(args.argv))
    text = dump_detector_config(cfg, "\n".join(header))
    # validate the text as a reader will, then write it whole or not at all
    detector_config_from_text(text, args.out, robot=robot)
    atomic_write_text(args.out, text)
    calibration = cfg.calibration
    assert calibration is not None
    on_rho = (
        f"safety margin {args.margin} on rho_c"
        if args.tail_hours is None
        else f"rho_c for one false alarm in {args.tail_hours:g} h per module (tail model)"
    )
    print(f"{on_rho}, {args.time_margin} on t_c; written to {args.out}")
    cal_rows = []
    for mid, rec in sorted(calibration.modules.items()):
        st = cfg.settings_for(mid)
        values = (rec.t_settle, st.t_c, rec.e_steady, rec.e_after_tc, st.rho_c, rec.e_max)
        h = held.get(mid)
        cal_rows.append(
            [mid, rec.runs, *(f"{v:.4g}" for v in values)]
            + ([h.runs, h.false_alarms, f"{h.margin_used:.3g}"] if h else ["-", "-", "-"])
        )
    headers = ["module", "runs", "t_settle [s]", "t_c [s]", "e_steady [Nm]", "max|e| after t_c [Nm]"]
    print_table([*headers, "rho_c [Nm]", "max|e| [Nm]", "held out", "false alarms", "max|e|/rho_c"], cal_rows)
    for mid, rec in sorted(calibration.modules.items()):
        if rec.t_settle > 0.5 * rec.duration:
            print(
                f"warning: module {mid} settled only after {rec.t_settle:.1f} s of a {rec.duration:.1f} s log; "
                "a longer fault-free log gives a more trustworthy t_c",
                file=sys.stderr,
            )
    for mid, h in held.items():
        if h.false_alarms or h.margin_used >= HOLDOUT_WARNING:
            print(
                f"warning: module {mid} on the held-out logs: {h.false_alarms} false alarm(s), |e| up to "
                f"{h.margin_used:.0%} of its threshold: calibrate on motions and loads more like those",
                file=sys.stderr,
            )
    if not out:
        print("warning: no held-out log: nothing says how this threshold does on data it did not see", file=sys.stderr)
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from mrr_contract.config import load_robot_config
    from mrr_contract.logs import write_sample_log
    from sim_bus.prescribed import PrescribedMotion, synthesize_robot_log

    robot = load_robot_config(args.robot)
    ids = {m.id for m in robot.modules}
    for f in args.fault:
        if f.module not in ids:
            raise UsageError(f"--fault names module {f.module}; the robot has modules {sorted(ids)}")
    samples = args.duration * args.rate * len(robot.modules)
    if samples > 5e7:
        raise UsageError(
            f"--duration {args.duration:g} s at --rate {args.rate:g} Hz is {samples:.3g} samples; at most 5e7 per log"
        )
    motion = PrescribedMotion(
        duration=args.duration,
        rate=args.rate,
        faults=tuple(args.fault),
        velocity_noise=args.velocity_noise,
        torque_noise=args.torque_noise,
        seed=args.seed,
    )
    try:
        log = synthesize_robot_log(robot, motion)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    comments = [
        "prescribed-motion log (sim_bus.prescribed): inverse dynamics of the paper's eq (1)-(2), (14)",
        f"robot {robot.name}; duration {args.duration} s at {args.rate} Hz; seed {args.seed}; "
        f"velocity noise {args.velocity_noise} rad/s, torque noise {args.torque_noise} Nm",
    ] + [f"fault: {f.kind} on module {f.module} from t={f.onset} s, size {f.size}, end {f.end}" for f in args.fault]
    write_sample_log(args.out, log, comments)
    print(f"{len(log)} samples written to {args.out}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``detect``, ``calibrate`` and ``synth``."""
    p = sub.add_parser(
        "detect",
        help="run one detector per module over a recorded sample log",
        description="Run the paper's detector for each module over a sample log (CSV: t, module, q, qd, tau_cmd, "
        "tau_s; Parquet with the same columns; or an MCAP recording of mrr record, its /module/<id>/sample "
        "messages) and write the residuals (t, module, e, threshold, fault, tau_f, tau_f_hat, theta_0..theta_3). "
        "The detector runs compiled (numba) and logs are read by pyarrow; --engine python runs the pure form, whose "
        "residuals are the same to 1e-12.",
    )
    p.add_argument(
        "--samples",
        required=True,
        metavar="LOG",
        help="sample log: .csv, .csv.gz, .parquet or an MCAP recording (.mcap)",
    )
    p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file (default: the paper's two-link robot)")
    p.add_argument(
        "--detector",
        metavar="DETECTOR.yaml",
        help="detector settings (default: configs/detectors/paper_two_link.yaml, the study's best)",
    )
    p.add_argument(
        "--out",
        type=out_file,
        metavar="RESIDUALS.csv",
        help="residual log to write: .csv, .csv.gz, or .parquet (every digit, and several times faster; needs "
        "pyarrow); without it, the summary alone",
    )
    add_engine(p)
    p.add_argument("--json", action="store_true", help="print the per-module summary as JSON")
    p.add_argument(
        "--jobs",
        type=jobs,
        default=0,
        metavar="N",
        help="worker processes, one module each, where the pure-Python engine writes a CSV (default: auto, 1 for "
        "small logs); the compiled engine runs the modules on threads of one process",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_detect)

    p = sub.add_parser(
        "calibrate",
        help="determine each module's t_c and rho_c from fault-free logs",
        description="Run each module's detector over fault-free logs and set its convergence time t_c and threshold "
        "rho_c (eq 53) with a safety margin; writes a detector file for `mrr detect --detector`.",
    )
    p.add_argument(
        "--samples",
        required=True,
        action="append",
        metavar="LOG",
        help="fault-free log (.csv, .csv.gz or .mcap); repeat for several",
    )
    p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file (default: the paper's two-link robot)")
    p.add_argument(
        "--detector", metavar="DETECTOR.yaml", help="base detector settings (default: the paper's, uncalibrated)"
    )
    p.add_argument(
        "--initial-scale",
        type=scale4,
        action="append",
        metavar="B,FC,FS,FTAU",
        help="also run from theta_hat(0) = these factors x the robot file's friction; repeat for several "
        "(e.g. 1.3,0.7,1.3,0.7 and 0.7,1.3,0.7,1.3 for the paper's +-30%%)",
    )
    p.add_argument(
        "--initial-draws",
        type=nonnegative_int,
        default=0,
        metavar="N",
        help="also run from N initial estimates drawn at random (factors in 1 +- SPREAD), stepped together",
    )
    p.add_argument(
        "--initial-spread",
        type=spread,
        default=0.3,
        metavar="SPREAD",
        help="the drawn factors' spread (default 0.3: the paper's +-30%%)",
    )
    p.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the drawn initial estimates (default 0)")
    p.add_argument(
        "--holdout",
        type=nonnegative_int,
        metavar="K",
        help="keep the last K logs of --samples out of the calibration and report on them "
        "(default: a quarter, at least one of two or more)",
    )
    p.add_argument(
        "--holdout-samples",
        action="append",
        metavar="LOG.csv",
        help="fault-free log to report on, not to calibrate on (instead of --holdout); repeat for several",
    )
    p.add_argument("--margin", type=above_one, default=1.5, help="rho_c = MARGIN x max |e| after t_c (default 1.5)")
    p.add_argument(
        "--tail-hours",
        type=positive,
        default=None,
        metavar="H",
        help="instead of --margin: rho_c = the level a 1-s maximum of |e| passes once in H hours per module, on a "
        "Gumbel law fitted to the logs' 1-s maxima after t_c (needs at least 20 s of each module after t_c)",
    )
    p.add_argument(
        "--time-margin", type=at_least_one, default=1.2, help="t_c = TIME_MARGIN x settling time (default 1.2)"
    )
    p.add_argument(
        "--steady-fraction",
        type=fraction,
        default=0.25,
        help="trailing fraction of each log taken as steady (default 0.25)",
    )
    p.add_argument(
        "--settle-factor",
        type=at_least_one,
        default=2.0,
        help="settled once |e| stays below this multiple of its steady level (default 2)",
    )
    p.add_argument("--out", required=True, type=out_file, metavar="DETECTOR.yaml", help="detector file to write")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    add_engine(p)
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser(
        "synth",
        help="write a prescribed-motion sample log of the two-link robot",
        description="Write a sample log of a two-module robot moving along a prescribed motion, computed by the "
        "paper's inverse dynamics, with optional additive actuator faults (eq 14) and sensor noise.",
    )
    p.add_argument(
        "--out", required=True, type=out_file, metavar="LOG.csv", help="sample log to write (.csv or .csv.gz)"
    )
    p.add_argument("--robot", metavar="ROBOT.yaml", help="two-module robot file (default: the paper's)")
    p.add_argument("--duration", type=positive, default=32.0, help="[s] (default 32)")
    p.add_argument("--rate", type=positive, default=1000.0, help="sample rate [Hz] (default 1000)")
    p.add_argument(
        "--fault",
        type=additive_fault,
        action="append",
        default=[],
        metavar="KIND:MODULE:ONSET:SIZE[:END]",
        help="additive fault: step (SIZE in Nm) or ramp (SIZE in Nm/s); repeatable",
    )
    p.add_argument("--velocity-noise", type=nonnegative, default=0.0, help="std of velocity noise [rad/s]")
    p.add_argument("--torque-noise", type=nonnegative, default=0.0, help="std of torque sensor noise [Nm]")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.set_defaults(func=_cmd_synth)
