"""The ``mrr`` command: one entry point, a subcommand per job, ``--help`` on each.

Exit status: 0 success, 2 bad arguments, configuration or input (the message names
the value and where it is), 1 any other failure.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mrr_contract.errors import ConfigError, MrrError, PlantDivergedError
from mrr_contract.zenoh_session import RouterUnreachableError

__all__ = ["main"]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


def _floats(text: str, n: int, what: str) -> list[float]:
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: {text!r} is not {n} comma-separated numbers") from None
    if len(values) != n:
        raise argparse.ArgumentTypeError(f"{what}: {text!r} has {len(values)} numbers, expected {n}")
    return values


def _scale4(text: str) -> list[float]:
    return _floats(text, 4, "--initial-scale")


def _ranged(text: str, ok: Any, allowed: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not ok(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be {allowed}")
    return v


def _above_one(text: str) -> float:
    return _ranged(text, lambda v: 1.0 < v < float("inf"), "a finite number > 1")


def _at_least_one(text: str) -> float:
    return _ranged(text, lambda v: 1.0 <= v < float("inf"), "a finite number >= 1")


def _fraction(text: str) -> float:
    return _ranged(text, lambda v: 0.0 < v < 1.0, "between 0 and 1 (exclusive)")


def _jobs(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is not allowed: must be >= 1, or 0 for automatic")
    return v


def _module_ids(text: str) -> list[int]:
    """``1,2,3`` -> [1, 2, 3]: module ids, positive integers (``""``: none)."""
    try:
        ids = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        ids = [0]
    if any(i < 1 for i in ids):
        raise argparse.ArgumentTypeError(f"{text!r}: expected module ids >= 1 separated by commas, e.g. 1,2")
    return ids


def _positive(text: str) -> float:
    return _ranged(text, lambda v: 0.0 < v < float("inf"), "a positive finite number")


def _nonnegative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= v < float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return v


def _fault(text: str) -> Any:
    from sim_bus.prescribed import AdditiveFault

    parts = text.split(":")
    if len(parts) not in (4, 5) or parts[0] not in ("step", "ramp"):
        raise argparse.ArgumentTypeError(
            f"--fault {text!r}: expected KIND:MODULE:ONSET:SIZE[:END] with KIND step or ramp (e.g. ramp:1:29:1.0)"
        )
    try:
        module = int(parts[1])
        onset, size = float(parts[2]), float(parts[3])
        end = float(parts[4]) if len(parts) == 5 else None
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--fault {text!r}: MODULE must be an integer, ONSET, SIZE, END numbers"
        ) from None
    return AdditiveFault(module=module, kind=parts[0], onset=onset, size=size, end=end)  # type: ignore[arg-type]


def _print_table(headers: list[str], rows: list[list[Any]]) -> None:
    cells = [headers] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[j]) for r in cells) for j in range(len(headers))]
    for r in cells:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))


def _progress(quiet: bool) -> Any:
    if quiet:
        return None
    return lambda msg: print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- detect
def _file_size(path: str) -> float:
    try:
        return float(os.path.getsize(path))
    except OSError:
        return 0.0


def _detect_comments(args: argparse.Namespace) -> list[str]:
    return [
        f"mrr detect over {args.samples}",
        f"robot: {args.robot or 'paper two-link (default)'}; detector: {args.detector or 'paper settings (default)'}",
    ]


def _cmd_detect(args: argparse.Namespace) -> int:
    from module_agent.offline import auto_jobs, detect_log_to_csv, start_workers
    from mrr_contract.config import load_detector_config, load_robot_config
    from mrr_contract.logs import read_sample_log

    robot = load_robot_config(args.robot)
    config = load_detector_config(args.detector, robot=robot)
    t0 = time.perf_counter()
    # a log of >= ~200 000 rows (~14 MB of CSV) gets one worker per module; start them while reading
    pool = None
    if args.jobs != 1 and (args.jobs > 1 or _file_size(args.samples) > 14e6):
        pool = start_workers(args.jobs or (os.cpu_count() or 1))
    try:
        log = read_sample_log(args.samples)
        t1 = time.perf_counter()
        jobs = args.jobs or auto_jobs(len(log), len(log.module_ids))
        summaries = detect_log_to_csv(
            log,
            robot,
            config,
            args.out,
            _detect_comments(args),
            jobs=jobs,
            progress=_progress(args.quiet or args.json),
            pool=pool if jobs > 1 else None,
        )
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    t2 = time.perf_counter()
    if args.json:
        print(json.dumps([s.__dict__ for s in summaries], indent=2))
        return EXIT_OK
    print(f"{len(log)} samples of {len(summaries)} module(s) from {args.samples} -> {args.out}")
    _print_table(
        ["module", "samples", "t_c [s]", "rho_c [Nm]", "max|e| after t_c* [Nm]", "max|e| [Nm]", "first fault [s]"],
        [
            [
                s.module,
                s.samples,
                f"{s.t_c:.4g}",
                f"{s.rho_c:.4g}",
                f"{s.max_abs_e_monitoring:.4g}",
                f"{s.max_abs_e:.4g}",
                f"{s.first_fault_time:.3f}" if s.first_fault_time is not None else "none",
            ]
            for s in summaries
        ],
    )
    print("* before the module's first flagged sample")
    faulty = [s.module for s in summaries if s.first_fault_time is not None]
    print(f"fault flagged on module(s) {faulty}" if faulty else "no fault flagged")
    if not args.quiet:
        print(
            f"read {t1 - t0:.2f} s, detect and write {t2 - t1:.2f} s ({jobs} process(es)): "
            f"{len(log) / (t2 - t0):,.0f} samples/s",
            file=sys.stderr,
        )
    return EXIT_OK


# ---------------------------------------------------------------- calibrate
def _cmd_calibrate(args: argparse.Namespace) -> int:
    from module_agent.offline import calibrate_logs
    from mrr_contract.config import (
        default_config_path,
        detector_config_from_text,
        dump_detector_config,
        load_detector_config,
        load_robot_config,
    )
    from mrr_contract.logs import atomic_write_text, read_sample_log

    robot = load_robot_config(args.robot)
    # the uncalibrated settings by default: calibration never starts from earlier t_c / rho_c
    base = load_detector_config(args.detector or default_config_path("detectors/paper_settings.yaml"))
    logs = [read_sample_log(p) for p in args.samples]
    cfg = calibrate_logs(
        logs,
        robot,
        base,
        initial_scales=args.initial_scale,
        margin=args.margin,
        time_margin=args.time_margin,
        steady_fraction=args.steady_fraction,
        settle_factor=args.settle_factor,
        progress=_progress(args.quiet),
    )
    header = (
        "Detector settings calibrated by `mrr calibrate` from fault-free logs.\n"
        f"Safety margin: rho_c = {args.margin} x the largest |e| after t_c in any run; "
        f"t_c = {args.time_margin} x the latest settling time\n"
        f"(settled: |e| stays below {args.settle_factor} x its level "
        f"over the last {args.steady_fraction} of the run).\n"
        "Command: mrr " + " ".join(args.argv)
    )
    text = dump_detector_config(cfg, header)
    # validate the text as a reader will, then write it whole or not at all
    detector_config_from_text(text, args.out, robot=robot)
    atomic_write_text(args.out, text)
    assert cfg.calibration is not None
    print(f"safety margin {args.margin} on rho_c, {args.time_margin} on t_c; written to {args.out}")
    cal_rows = []
    for mid, rec in sorted(cfg.calibration.modules.items()):
        s = cfg.settings_for(mid)
        values = (rec.t_settle, s.t_c, rec.e_steady, rec.e_after_tc, s.rho_c, rec.e_max)
        cal_rows.append([mid, rec.runs, *(f"{v:.4g}" for v in values)])
    headers = ["module", "runs", "t_settle [s]", "t_c [s]", "e_steady [Nm]", "max|e| after t_c [Nm]"]
    _print_table([*headers, "rho_c [Nm]", "max|e| [Nm]"], cal_rows)
    for mid, rec in sorted(cfg.calibration.modules.items()):
        if rec.t_settle > 0.5 * rec.duration:
            print(
                f"warning: module {mid} settled only after {rec.t_settle:.1f} s of a {rec.duration:.1f} s log; "
                "a longer fault-free log gives a more trustworthy t_c",
                file=sys.stderr,
            )
    return EXIT_OK


# ---------------------------------------------------------------- synth
def _cmd_synth(args: argparse.Namespace) -> int:
    from mrr_contract.config import load_robot_config
    from mrr_contract.logs import write_sample_log
    from sim_bus.prescribed import PrescribedMotion, synthesize_robot_log

    robot = load_robot_config(args.robot)
    ids = {m.id for m in robot.modules}
    for f in args.fault:
        if f.module not in ids:
            raise _UsageError(f"--fault names module {f.module}; the robot has modules {sorted(ids)}")
    samples = args.duration * args.rate * len(robot.modules)
    if samples > 5e7:
        raise _UsageError(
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
        raise _UsageError(str(exc)) from None
    comments = [
        "prescribed-motion log (sim_bus.prescribed): inverse dynamics of the paper's eq (1)-(2), (14)",
        f"robot {robot.name}; duration {args.duration} s at {args.rate} Hz; seed {args.seed}; "
        f"velocity noise {args.velocity_noise} rad/s, torque noise {args.torque_noise} Nm",
    ] + [f"fault: {f.kind} on module {f.module} from t={f.onset} s, size {f.size}, end {f.end}" for f in args.fault]
    write_sample_log(args.out, log, comments)
    print(f"{len(log)} samples written to {args.out}")
    return EXIT_OK


def _check_out(args: argparse.Namespace) -> None:
    out = getattr(args, "out", None)
    # every --out is a file but those of reproduce and secure-config, which are folders
    if out is None:
        return
    if args.command in ("reproduce", "secure-config"):
        if Path(out).exists() and not Path(out).is_dir():
            raise _UsageError(f"--out {out!r} is a file; {args.command} writes into a folder")
    elif Path(out).is_dir():
        raise _UsageError(f"--out {out!r} is a folder; give a file path")


# ---------------------------------------------------------------- simulate
def _cmd_simulate(args: argparse.Namespace) -> int:
    from mrr_contract.logs import write_sample_log
    from mrr_contract.scenario import load_scenario
    from sim_bus.simulate import simulate

    scenario = load_scenario(args.scenario)
    updates: dict[str, Any] = {}
    if args.seed is not None:
        updates["seed"] = args.seed
    if args.duration is not None:
        updates["duration"] = args.duration
    scenario = scenario.model_copy(update=updates)
    show = _progress(args.quiet)
    t0 = time.perf_counter()
    result = simulate(scenario, progress=(lambda f: show(f"simulating {f:4.0%}")) if show else None)
    wall = time.perf_counter() - t0
    faults = [f"{f.kind} on module {f.module} from t={f.onset} s" for f in scenario.faults]
    write_sample_log(
        args.out,
        result.log,
        [f"mrr simulate {args.scenario}: seed {scenario.seed}, {scenario.duration} s", f"faults: {faults or 'none'}"],
    )
    print(
        f"{len(result.log)} samples of {len(result.module_ids)} module(s), {scenario.duration:g} s simulated in "
        f"{wall:.1f} s ({scenario.duration / wall:.0f}x real time) -> {args.out}"
    )
    return EXIT_OK


# ---------------------------------------------------------------- reproduce
def _cmd_reproduce(args: argparse.Namespace) -> int:
    from sim_bus.reproduce import reproduce

    t0 = time.perf_counter()
    records = reproduce(args.out, figures=not args.no_figures, progress=_progress(args.quiet))
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps([r.__dict__ for r in records], indent=2))
        return EXIT_OK
    rows = [
        [
            r.run,
            r.fault,
            r.faulty_module if r.faulty_module is not None else "-",
            r.module,
            "yes" if r.detected else "no",
            f"{r.detection_time:.3f}" if r.detection_time is not None else "-",
            f"{r.delay:.3f}" if r.delay is not None else "-",
            r.false_alarms_before_onset,
            f"{r.max_abs_e_before_onset:.4g}",
            f"{r.rho_c:.4g}",
        ]
        for r in records
    ]
    _print_table(
        [
            "run",
            "fault",
            "faulty",
            "module",
            "detected",
            "at [s]",
            "delay [s]",
            "false alarms",
            "max|e| before",
            "rho_c",
        ],
        rows,
    )
    good = all((r.detected == (r.module == r.faulty_module)) and r.false_alarms_before_onset == 0 for r in records)
    print(
        ("every fault detected on its joint only, no false alarm" if good else "NOT every fault isolated cleanly")
        + f"; {len({r.run for r in records})} runs in {wall:.1f} s; results, figures and logs in {args.out}"
    )
    return EXIT_OK if good else EXIT_FAILURE


# ---------------------------------------------------------------- services
def _cmd_agent(args: argparse.Namespace) -> int:
    from module_agent.service import run_agent
    from mrr_contract.config import check_detector_for_robot, load_detector_config
    from mrr_contract.zenoh_session import zenoh_config

    robot = _load_robot(args)
    if args.module not in {m.id for m in robot.modules}:
        raise _UsageError(f"--module {args.module}: the robot file has modules {[m.id for m in robot.modules]}")
    detector = load_detector_config(args.detector)
    # an agent needs settings for its own module only
    check_detector_for_robot(detector, robot, args.detector or "the paper's detector settings", modules=[args.module])
    return run_agent(
        args.module,
        robot,
        detector,
        zenoh_config(args),
        prefix=args.prefix,
        heartbeat=args.heartbeat,
        stale_timeout=args.stale_timeout,
        checkpoint=args.checkpoint,
        checkpoint_period=args.checkpoint_period,
        checkpoint_max_age=args.checkpoint_max_age,
    )


def _cmd_supervisor(args: argparse.Namespace) -> int:
    from mrr_contract.zenoh_session import zenoh_config
    from supervisor.service import run_supervisor

    robot = _load_robot(args)
    expected = args.expect if args.expect is not None else [m.id for m in robot.modules]
    return run_supervisor(
        robot.name,
        zenoh_config(args),
        expected=expected,
        events_file=args.events_file,
        prefix=args.prefix,
        stale_timeout=args.stale_timeout,
    )


def _query(args: argparse.Namespace, key: str) -> bytes:
    from mrr_contract.zenoh_session import first_reply, open_session, zenoh_config

    with open_session(zenoh_config(args), wait=args.timeout, what=f"mrr {args.command}") as session:
        payload = first_reply(session, key, timeout=args.timeout)
    if payload is not None:
        return payload
    raise _NoAnswerError(f"no supervisor answered on {key} within {args.timeout} s")


def _load_robot(args: argparse.Namespace, default: str | None = None) -> Any:
    """The robot file of ``--robot`` (or ``default``), named as ``--robot-name`` says (the name the keys use)."""
    from mrr_contract.config import default_config_path, load_robot_config

    robot = load_robot_config(args.robot or (default_config_path(default) if default else None))
    if not args.robot_name:
        return robot
    if not re.fullmatch(r"[A-Za-z0-9_-]+", args.robot_name):
        raise _UsageError(f"--robot-name {args.robot_name!r}: use letters, digits, '_' and '-' only")
    return robot.model_copy(update={"name": args.robot_name})


def _robot_keys(args: argparse.Namespace) -> Any:
    from mrr_contract.wire import Keys

    return Keys(_load_robot(args).name, args.prefix)


def _cmd_status(args: argparse.Namespace) -> int:
    from mrr_contract.wire import Level, SupervisorHealth, decode

    snap = decode(SupervisorHealth, _query(args, _robot_keys(args).supervisor_health))
    if args.json:
        print(json.dumps(snap.model_dump(), indent=2))
        return EXIT_OK
    print(f"robot {snap.robot}: {Level(snap.level).name} - {snap.message}")
    _print_table(
        ["module", "level", "state", "present", "expected", "detected at [s]", "message"],
        [
            [
                v.module,
                Level(v.level).name,
                v.state,
                "yes" if v.present else "no",
                "yes" if v.expected else "no",
                f"{v.detection_time:.3f}" if v.detection_time is not None else "-",
                v.message,
            ]
            for v in snap.modules
        ],
    )
    return EXIT_OK


def _cmd_events(args: argparse.Namespace) -> int:
    events = json.loads(_query(args, _robot_keys(args).supervisor_events))
    if args.json:
        print(json.dumps(events, indent=2))
        return EXIT_OK
    _print_table(
        ["seq", "time (UTC)", "event", "module", "detected at [s]", "detail"],
        [
            [
                e["seq"],
                time.strftime("%H:%M:%S", time.gmtime(e["stamp"])) + f".{int(e['stamp'] % 1 * 1000):03d}",
                e["kind"],
                e["module"],
                f"{e['detection_time']:.3f}" if e["detection_time"] is not None else "-",
                e["detail"],
            ]
            for e in events
        ],
    )
    return EXIT_OK


def _cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    import zenoh

    from mrr_contract.zenoh_session import zenoh_config

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda _s, _f: stop.set())
    conf = zenoh_config(args)
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:  # a port in use, a certificate or a dictionary file missing
        raise ConfigError("mrr router", [("", f"cannot start: {exc}")]) from None
    with session:
        listen = json.loads(conf.get_json("listen/endpoints"))
        where = ", ".join(listen) if listen else "Zenoh's default endpoints"
        print(f"mrr router: listening on {where}", file=sys.stderr, flush=True)
        stop.wait()
    return EXIT_OK


def _cmd_secure_config(args: argparse.Namespace) -> int:
    from mrr_contract.zenoh_security import (
        TlsFiles,
        demo_passwords,
        random_passwords,
        roles,
        secured_deployment,
        write_deployment,
    )

    robot = _load_robot(args, default="robots/paper_two_link_plus.yaml")
    modules = args.modules if args.modules is not None else [m.id for m in robot.modules]
    users = list(roles(robot.name, modules, args.prefix))
    passwords = demo_passwords(users) if args.demo_passwords else random_passwords(users)
    tls = None
    if args.tls_dir:
        tls = TlsFiles.in_dir(args.tls_dir)
        if not args.endpoint.startswith("tls/"):
            raise _UsageError(f"--endpoint {args.endpoint!r}: with --tls-dir the endpoint must be tls/HOST:PORT")
    elif args.endpoint.startswith("tls/"):
        raise _UsageError(f"--endpoint {args.endpoint!r}: a tls/ endpoint needs --tls-dir (the certificates)")
    if not modules:
        raise _UsageError("--modules: give at least one module id")
    try:
        files = secured_deployment(robot.name, modules, passwords, args.prefix, args.endpoint, tls)
    except ValueError as exc:
        raise _UsageError(str(exc)) from None
    for path in write_deployment(files, Path(args.out)):
        print(path)
    print(
        f"mrr secure-config: router.json5 for the router, one client file per user ({', '.join(users)})"
        + ("; demo passwords: for loopback tests only" if args.demo_passwords else ""),
        file=sys.stderr,
    )
    return EXIT_OK


def _cmd_sim(args: argparse.Namespace) -> int:
    from mrr_contract.scenario import ScenarioConfig, load_scenario
    from mrr_contract.zenoh_session import zenoh_config
    from sim_bus.service import run_sim

    inventory = _load_robot(args, default="robots/paper_two_link_plus.yaml")
    scenario = load_scenario(args.scenario) if args.scenario else ScenarioConfig()
    initial = args.modules or len(inventory.modules)
    if not 1 <= initial <= len(inventory.modules):
        raise _UsageError(f"--modules {initial}: the robot file has {len(inventory.modules)} modules")
    return run_sim(inventory, initial, scenario, zenoh_config(args), prefix=args.prefix, duration=args.duration)


def _sim_query(args: argparse.Namespace, name: str, body: dict[str, Any]) -> int:
    import msgpack

    from mrr_contract.zenoh_session import first_reply, open_session, zenoh_config

    key = _robot_keys(args).sim(name)
    with open_session(zenoh_config(args), wait=args.timeout, what=f"mrr {args.command}") as session:
        raw = first_reply(session, key, msgpack.packb(body), timeout=args.timeout)
    if raw is not None:
        answer = msgpack.unpackb(raw)
        print(json.dumps(answer))
        if not answer.get("ok", True):
            raise _UsageError(str(answer.get("error")))
        return EXIT_OK
    raise _NoAnswerError(f"no simulator answered on {key} within {args.timeout} s")


def _cmd_inject(args: argparse.Namespace) -> int:
    body: dict[str, Any] = {"module": args.module, "kind": args.kind, "in": args.in_, "rate": args.rate}
    if args.for_ is not None:
        body["for"] = args.for_
    if args.level is not None:
        body["level"] = args.level
    return _sim_query(args, "inject", body)


def _cmd_plug(args: argparse.Namespace) -> int:
    return _sim_query(args, "plug", {})


def _cmd_unplug(args: argparse.Namespace) -> int:
    return _sim_query(args, "unplug", {"module": args.module})


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    return run_demo(args)


class _NoAnswerError(MrrError):
    """A query nobody answered."""


class _UsageError(MrrError):
    """A command-line value that cannot be used."""


def build_parser() -> argparse.ArgumentParser:
    """The ``mrr`` argument parser (exposed for tests and docs)."""
    parser = argparse.ArgumentParser(
        prog="mrr",
        description="Model-based fault detection for modular and reconfigurable robots with joint torque sensing.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "detect",
        help="run one detector per module over a recorded sample log",
        description="Run the paper's detector for each module over a sample log (CSV: t, module, q, qd, tau_cmd, "
        "tau_s) and write the residuals (t, module, e, threshold, fault, tau_f, tau_f_hat, theta_0..theta_3).",
    )
    p.add_argument("--samples", required=True, metavar="LOG.csv", help="sample log (.csv or .csv.gz)")
    p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file (default: the paper's two-link robot)")
    p.add_argument("--detector", metavar="DETECTOR.yaml", help="detector settings (default: the paper's, calibrated)")
    p.add_argument("--out", required=True, metavar="RESIDUALS.csv", help="residual log to write (.csv or .csv.gz)")
    p.add_argument("--json", action="store_true", help="print the per-module summary as JSON")
    p.add_argument(
        "--jobs",
        type=_jobs,
        default=0,
        metavar="N",
        help="worker processes, one module each (default: auto, 1 for small logs)",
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
        "--samples", required=True, action="append", metavar="LOG.csv", help="fault-free log; repeat for several"
    )
    p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file (default: the paper's two-link robot)")
    p.add_argument(
        "--detector", metavar="DETECTOR.yaml", help="base detector settings (default: the paper's, uncalibrated)"
    )
    p.add_argument(
        "--initial-scale",
        type=_scale4,
        action="append",
        metavar="B,FC,FS,FTAU",
        help="also run from theta_hat(0) = these factors x the robot file's friction; repeat for several "
        "(e.g. 1.3,0.7,1.3,0.7 and 0.7,1.3,0.7,1.3 for the paper's +-30%%)",
    )
    p.add_argument("--margin", type=_above_one, default=1.5, help="rho_c = MARGIN x max |e| after t_c (default 1.5)")
    p.add_argument(
        "--time-margin", type=_at_least_one, default=1.2, help="t_c = TIME_MARGIN x settling time (default 1.2)"
    )
    p.add_argument(
        "--steady-fraction",
        type=_fraction,
        default=0.25,
        help="trailing fraction of each log taken as steady (default 0.25)",
    )
    p.add_argument(
        "--settle-factor",
        type=_at_least_one,
        default=2.0,
        help="settled once |e| stays below this multiple of its steady level (default 2)",
    )
    p.add_argument("--out", required=True, metavar="DETECTOR.yaml", help="detector file to write")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser(
        "synth",
        help="write a prescribed-motion sample log of the two-link robot",
        description="Write a sample log of a two-module robot moving along a prescribed motion, computed by the "
        "paper's inverse dynamics, with optional additive actuator faults (eq 14) and sensor noise.",
    )
    p.add_argument("--out", required=True, metavar="LOG.csv", help="sample log to write (.csv or .csv.gz)")
    p.add_argument("--robot", metavar="ROBOT.yaml", help="two-module robot file (default: the paper's)")
    p.add_argument("--duration", type=_positive, default=32.0, help="[s] (default 32)")
    p.add_argument("--rate", type=_positive, default=1000.0, help="sample rate [Hz] (default 1000)")
    p.add_argument(
        "--fault",
        type=_fault,
        action="append",
        default=[],
        metavar="KIND:MODULE:ONSET:SIZE[:END]",
        help="additive fault: step (SIZE in Nm) or ramp (SIZE in Nm/s); repeatable",
    )
    p.add_argument("--velocity-noise", type=_nonnegative, default=0.0, help="std of velocity noise [rad/s]")
    p.add_argument("--torque-noise", type=_nonnegative, default=0.0, help="std of torque sensor noise [Nm]")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.set_defaults(func=_cmd_synth)

    p = sub.add_parser(
        "simulate",
        help="simulate a scenario (closed-loop plant, controllers, faults) and write its sample log",
        description="Run a scenario of configs/scenarios (or your own) on the simulated robot and write the samples "
        "the modules publish, in the CSV format `mrr detect` reads. Needs the optional 'sim' install (pinocchio).",
    )
    p.add_argument("--scenario", required=True, metavar="SCENARIO.yaml", help="scenario file")
    p.add_argument("--out", required=True, metavar="LOG.csv", help="sample log to write (.csv or .csv.gz)")
    p.add_argument("--seed", type=_jobs, metavar="SEED", help="override the scenario's noise seed (>= 0)")
    p.add_argument("--duration", type=_positive, help="override the scenario's duration [s]")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "reproduce",
        help="run the paper's Section IV experiments: table, figures and logs",
        description="Free-swinging, ramp and saturation faults at t = 29 s on joint 1, then joint 2, plus a fault-free "
        "run: simulate, detect, score. Writes results.md, results.json, one figure per run (like the paper's "
        "Figs. 4-9) and the sample logs.",
    )
    p.add_argument("--out", default="out/reproduce", metavar="DIR", help="output folder (default out/reproduce)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_reproduce)

    from mrr_contract.zenoh_session import add_zenoh_arguments

    def robot_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file (default: the paper's two-link robot)")
        p.add_argument("--robot-name", help="robot name in the keys (default: the robot file's name)")
        p.add_argument("--prefix", default="mrr", help="key prefix (default mrr)")

    p = sub.add_parser(
        "agent",
        help="run one module's fault detection agent on Zenoh",
        description="Subscribe to one module's samples, run its detector, publish residuals and health, "
        "declare a liveliness token, answer status and reset queries.",
    )
    p.add_argument("--module", required=True, type=int, metavar="ID", help="module id")
    robot_args(p)
    p.add_argument("--detector", metavar="DETECTOR.yaml", help="detector settings (default: the paper's, calibrated)")
    p.add_argument("--heartbeat", type=_positive, default=0.25, help="health heartbeat period [s] (default 0.25)")
    p.add_argument("--stale-timeout", type=_positive, default=1.0, help="STALE after this long without samples [s]")
    p.add_argument("--checkpoint", metavar="FILE", help="resume from / save the detector's state in FILE")
    p.add_argument("--checkpoint-period", type=_positive, default=1.0, help="save every this many seconds (default 1)")
    p.add_argument(
        "--checkpoint-max-age", type=_positive, default=300.0, help="refuse an older checkpoint [s] (default 300)"
    )
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_agent)

    p = sub.add_parser(
        "supervisor",
        help="discover agents, aggregate health, keep the event history",
        description="Find agents through liveliness, aggregate their health (worst child wins), record events "
        "(joined, left, fault, stale, recovered, ...) to disk, answer health and events queries.",
    )
    robot_args(p)
    p.add_argument(
        "--expect",
        type=_module_ids,
        metavar="IDS",
        help="expected module ids, e.g. 1,2 (default: the robot file's)",
    )
    p.add_argument("--events-file", metavar="FILE", help="JSON-lines event history, kept across restarts")
    p.add_argument("--stale-timeout", type=_positive, default=1.0, help="STALE after this long without health [s]")
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_supervisor)

    for name, func, what in (
        ("status", _cmd_status, "the supervisor's aggregated health"),
        ("events", _cmd_events, "the supervisor's event history"),
    ):
        p = sub.add_parser(name, help=f"print {what}", description=f"Query and print {what}.")
        robot_args(p)
        p.add_argument("--json", action="store_true", help="print JSON")
        p.add_argument("--timeout", type=_positive, default=3.0, help="query timeout [s]")
        add_zenoh_arguments(p)
        p.set_defaults(func=func)

    p = sub.add_parser(
        "sim",
        help="run the simulated robot in real time on Zenoh",
        description="Publish each module's samples as its hardware would (1 kHz), answer inject/plug/unplug/state "
        "queries. The robot file is the inventory: the chain starts with --modules of them.",
    )
    robot_args(p)
    p.add_argument("--modules", type=int, metavar="N", help="start with the first N modules (default: all)")
    p.add_argument("--scenario", metavar="SCENARIO.yaml", help="rate, noise, gains, trajectories, faults")
    p.add_argument("--duration", type=_positive, help="stop after this much simulated time [s]")
    add_zenoh_arguments(p)
    p.set_defaults(func=_cmd_sim)

    def query_args(p: argparse.ArgumentParser) -> None:
        robot_args(p)
        p.add_argument("--timeout", type=_positive, default=3.0, help="query timeout [s]")
        add_zenoh_arguments(p)

    p = sub.add_parser("inject", help="inject an actuator fault into the running simulator")
    p.add_argument("--module", type=int, required=True, metavar="ID")
    p.add_argument("--kind", choices=("free_swing", "ramp", "saturation"), required=True)
    p.add_argument("--in", dest="in_", type=_nonnegative, default=0.0, metavar="S", help="start in S simulated seconds")
    p.add_argument("--for", dest="for_", type=_positive, metavar="S", help="end after S seconds (default: lasting)")
    p.add_argument("--rate", type=float, default=1.0, help="ramp rate [Nm/s]")
    p.add_argument("--level", type=_positive, help="saturation level [Nm]")
    query_args(p)
    p.set_defaults(func=_cmd_inject)
    p = sub.add_parser("plug", help="plug the next module of the inventory into the running simulator")
    query_args(p)
    p.set_defaults(func=_cmd_plug)
    p = sub.add_parser("unplug", help="unplug the distal module from the running simulator")
    p.add_argument("--module", type=int, required=True, metavar="ID")
    query_args(p)
    p.set_defaults(func=_cmd_unplug)

    p = sub.add_parser(
        "demo",
        help="the main job: every service on loopback, the paper's fault, a hot-plug, the live view",
        description="Start router, supervisor, one agent per module and the simulated bus as separate processes on "
        "loopback; plug a third module and unplug it; inject the paper's fault; show the supervisor's view; print "
        "the events; stop everything.",
    )
    p.add_argument("--duration", type=_positive, default=31.0, help="simulated seconds to run (default 31)")
    p.add_argument("--fault", choices=("free_swing", "ramp", "saturation"), default="ramp")
    p.add_argument("--fault-joint", type=int, choices=(1, 2), default=1)
    p.add_argument("--fault-at", type=_nonnegative, default=29.0, help="[s] (default 29, as the paper)")
    p.add_argument("--plug-at", type=_nonnegative, default=8.0, help="plug module 3 at [s]")
    p.add_argument("--unplug-at", type=_nonnegative, default=18.0, help="unplug it at [s]")
    p.add_argument("--logs", metavar="DIR", help="keep the services' logs here (default: a temporary folder)")
    p.add_argument("--json", action="store_true", help="print the final status and the events as JSON")
    p.add_argument(
        "--secure",
        action="store_true",
        help="run under configs/zenoh: passwords and the ACL, one user per service (docs/security.md)",
    )
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser(
        "router",
        help="run an embedded Zenoh router",
        description="A Python Zenoh session in router mode, for deployments without zenohd.",
    )
    add_zenoh_arguments(p, default_mode="router")
    p.set_defaults(func=_cmd_router)

    p = sub.add_parser(
        "secure-config",
        help="write Zenoh configurations for a secured deployment (passwords, ACL, optional mutual TLS)",
        description="Write the router's configuration (user/password authentication and an access-control list that "
        "denies by default), its password dictionary and one client configuration per user: bus, module<N>, "
        "agent<N>, supervisor, dashboard, operator. Start each service with --config <its file>. See docs/security.md.",
    )
    robot_args(p)
    p.add_argument(
        "--modules",
        type=_module_ids,
        metavar="IDS",
        help="module ids, e.g. 1,2,3 (default: the robot file's)",
    )
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="the router's endpoint (default %(default)s)")
    p.add_argument(
        "--tls-dir",
        metavar="DIR",
        help="require mutual TLS with the certificates of scripts/make_certs.sh in DIR (relative: to --out)",
    )
    p.add_argument("--demo-passwords", action="store_true", help="fixed public passwords (loopback tests only)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write")
    p.set_defaults(func=_cmd_secure_config)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``mrr``; returns the exit status."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        _check_out(args)
        status: int = args.func(args)
        return status
    except (_NoAnswerError, RouterUnreachableError, PlantDivergedError) as exc:
        print(f"mrr {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except MrrError as exc:
        # configuration, log and argument errors: the message names the value and where it is
        print(f"mrr {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"mrr {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"mrr {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
