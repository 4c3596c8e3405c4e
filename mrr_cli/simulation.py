"""Simulation commands that run offline: ``mrr simulate`` (one scenario), ``mrr reproduce`` (Section IV) and
``mrr evaluate`` (the Monte-Carlo study of every detector on runs the calibration never saw)."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from typing import Any

from .args import (
    UsageError,
    count,
    jobs,
    nonnegative,
    nonnegative_int,
    out_dir,
    out_file,
    positive,
    print_table,
    progress,
)

__all__ = ["register"]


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
    show = progress(args.quiet)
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
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from experiments.paper import reproduce
    from mrr_contract.config import load_detector_config, load_robot_config

    detector = None
    if args.detector:  # checked against the paper's robot before anything runs
        detector = load_detector_config(args.detector, robot=load_robot_config())
    t0 = time.perf_counter()
    records = reproduce(
        args.out,
        detector=detector,
        figures=not args.no_figures,
        progress=progress(args.quiet),
        detector_source=args.detector,
    )
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps([asdict(r) for r in records], indent=2))
        return 0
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
    headers = ["run", "fault", "faulty", "module", "detected", "at [s]", "delay [s]", "false alarms"]
    print_table([*headers, "max|e| before", "rho_c"], rows)
    good = all((r.detected == (r.module == r.faulty_module)) and r.false_alarms_before_onset == 0 for r in records)
    print(
        ("every fault detected on its joint only, no false alarm" if good else "NOT every fault isolated cleanly")
        + f"; {len({r.run for r in records})} runs in {wall:.1f} s; results, figures and logs in {args.out}"
    )
    return 0 if good else 1


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from experiments.report import write_report
    from experiments.study import run_study
    from mrr_contract.study import load_study_config, quick_study

    study = load_study_config(args.study)
    if args.quick:
        study = quick_study(study)
    updates: dict[str, Any] = {}
    if args.seed is not None:
        updates["seed"] = args.seed
    if args.fault_free_hours is not None:
        updates["fault_free_hours"] = args.fault_free_hours
    if args.calibration_runs is not None:
        updates["calibration_runs"] = args.calibration_runs
    robots = study.robots
    if args.robots:
        unknown = [r for r in args.robots.split(",") if r not in robots]
        if unknown:
            raise UsageError(f"--robots {args.robots}: the study has no robot {unknown} (it has {list(robots)})")
        robots = {k: v for k, v in robots.items() if k in args.robots.split(",")}
    if args.fault_runs is not None:
        robots = {k: v.model_copy(update={"fault_runs": args.fault_runs}) for k, v in robots.items()}
    updates["robots"] = robots
    study = study.model_copy(update=updates)
    out = Path(args.out)
    results = run_study(study, out, jobs=args.jobs, progress=progress(args.quiet), fresh=args.fresh)
    report = write_report(results, out, "mrr " + " ".join(args.argv), figures=not args.no_figures)
    if args.json:
        print(json.dumps({"results": str(out / "results.json"), "report": str(report), "figures": results["figures"]}))
        return 0
    rows = []
    for robot, by in results["figures"].items():
        for name, f in by.items():
            rows.append(
                [
                    robot,
                    name,
                    f"{f['false_alarms_per_hour']:.2f}",
                    f"{f['detection_rate']:.1%}" if f["detection_rate"] is not None else "-",
                    f"{f['above_min_step']['missed']}/{f['above_min_step']['runs']}",
                    "-" if f["delay_p50"] is None else f"{f['delay_p50']:.3f}",
                    "-" if f["delay_p95"] is None else f"{f['delay_p95']:.3f}",
                    "-" if f["neighbour_flag_rate"] is None else f"{f['neighbour_flag_rate']:.1%}",
                ]
            )
    headers = [
        "robot",
        "detector",
        "false alarms/h",
        "detected",
        "missed > min",
        "delay p50 [s]",
        "p95 [s]",
        "neighbour",
    ]
    print_table(headers, rows)
    for robot, best in (results.get("recommended") or {}).items():
        target = "meets" if best["meets_target"] else "does not meet"
        print(f"{robot}: best per-module detector on the held-out runs: {best['name']} ({target} the target)")
    resumed = results.get("resumed_runs", 0)
    took = f"{results['wall_seconds'] / 60:.1f} min" + (f" (resumed {resumed} runs done before)" if resumed else "")
    print(f"{took}; report: {report}; figures and results.json in {out}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``simulate``, ``reproduce`` and ``evaluate``."""
    p = sub.add_parser(
        "simulate",
        help="simulate a scenario (closed-loop plant, controllers, faults) and write its sample log",
        description="Run a scenario of configs/scenarios (or your own) on the simulated robot and write the samples "
        "the modules publish, in the CSV format `mrr detect` reads. Needs the optional 'sim' install (pinocchio).",
    )
    p.add_argument("--scenario", required=True, metavar="SCENARIO.yaml", help="scenario file")
    p.add_argument(
        "--out", required=True, type=out_file, metavar="LOG.csv", help="sample log to write (.csv or .csv.gz)"
    )
    p.add_argument("--seed", type=nonnegative_int, metavar="SEED", help="override the scenario's noise seed (>= 0)")
    p.add_argument("--duration", type=positive, help="override the scenario's duration [s]")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "reproduce",
        help="run the paper's Section IV experiments: table, figures and logs",
        description="Free-swinging, ramp and saturation faults at t = 29 s on joint 1, then joint 2, plus a fault-free "
        "run: simulate, detect, score. Writes results.md, results.json, one figure per run (like the paper's "
        "Figs. 4-9) and the sample logs.",
    )
    p.add_argument(
        "--out", default="out/reproduce", type=out_dir, metavar="DIR", help="output folder (default out/reproduce)"
    )
    p.add_argument(
        "--detector",
        metavar="DETECTOR.yaml",
        help="detector settings (default: configs/detectors/paper.yaml, the paper's settings calibrated)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser(
        "evaluate",
        help="the Monte-Carlo study: every detector on motions, payloads and model errors it was not tuned on",
        description="Draw fault-free and fault runs of each robot of a study (motions, payloads, model error, "
        "noise, faults of every kind and size) from one seed; calibrate every detector on fault-free runs of their "
        "own draw; score them all on the others: false alarms per hour, detection, delays, isolation, ROC. Writes "
        "draw.json, calibration.json (and the detector files), runs.jsonl, results.json, report.md and figures; "
        "resumes a study that stopped. Needs the optional 'sim' install.",
    )
    p.add_argument("--study", metavar="STUDY.yaml", help="study file (default: configs/studies/default.yaml)")
    p.add_argument("--seed", type=nonnegative_int, metavar="SEED", help="override the study's seed")
    p.add_argument(
        "--out", default="out/evaluate", type=out_dir, metavar="DIR", help="output folder (default out/evaluate)"
    )
    p.add_argument("--jobs", type=jobs, help="worker processes (default: one per core)")
    p.add_argument("--robots", metavar="A,B", help="only these robots of the study")
    p.add_argument("--fault-runs", type=nonnegative_int, metavar="N", help="fault runs per robot (override)")
    p.add_argument("--fault-free-hours", type=nonnegative, metavar="H", help="fault-free hours per robot (override)")
    p.add_argument("--calibration-runs", type=count, metavar="N", help="calibration runs per robot (override)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="a smaller draw of the same study, for a look in a few minutes: a twentieth of its fault-free hours "
        "and fault runs, one instance per condition, calibration runs and excitations of at most 60 s (the options "
        "above still override)",
    )
    p.add_argument("--fresh", action="store_true", help="start over in --out instead of resuming")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--json", action="store_true", help="print the figures as JSON instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_evaluate)
