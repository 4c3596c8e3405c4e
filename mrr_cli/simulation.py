"""Simulation commands that run offline: ``mrr simulate`` (one scenario) and ``mrr reproduce`` (Section IV)."""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from typing import Any

from .args import nonnegative_int, out_dir, out_file, positive, print_table, progress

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

    t0 = time.perf_counter()
    records = reproduce(args.out, figures=not args.no_figures, progress=progress(args.quiet))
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


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``simulate`` and ``reproduce``."""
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
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_reproduce)
