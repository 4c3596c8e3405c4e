"""Commissioning a robot from its own data: ``mrr excite`` (a motion to record) and ``mrr identify`` (the robot
file's friction and rotor inertia from the recorded logs, with standard errors)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .args import (
    UsageError,
    fraction,
    module_ids,
    nonnegative_int,
    out_file,
    positive,
    print_table,
    progress,
    warn_about,
)

__all__ = ["register"]

UNITS = {
    "rotor_inertia": "kg m^2", "B": "Nm s/rad", "Fc": "Nm", "Fs": "Nm", "Ftau": "s^2/rad^2", "g1": "1/Nm",
    "g2": "1/Nm^2",
}  # fmt: skip


def _split(samples: list[str], explicit: list[str]) -> tuple[list[str], list[str]]:
    """The logs to identify on and those kept out: the ``explicit`` ones, else the last of two or more."""
    if explicit:
        return samples, explicit
    if len(samples) >= 2:
        return samples[:-1], samples[-1:]
    return samples, []


def _cmd_identify(args: argparse.Namespace) -> int:
    from module_agent.commissioning import RECORD_NAMES, dump_robot, identified_robot, identify_robot
    from module_agent.core.identification import IdentificationSettings
    from mrr_contract.config import load_robot_config, parse_yaml
    from mrr_contract.logs import atomic_write_text, read_sample_log

    robot = load_robot_config(args.robot)
    on, out = _split(args.samples, args.validate or [])
    logs = [read_sample_log(p, robot) for p in on]
    held = [read_sample_log(p, robot) for p in out]
    warn_about("identify", logs + held)
    settings = IdentificationSettings(
        alpha=args.alpha,
        beta=args.beta,
        inertia=not args.no_inertia,
        load=not args.no_load,
        instruments=not args.least_squares,
        max_relative_error=args.max_relative_error,
    )
    results = identify_robot(logs, robot, settings, held, args.modules, progress(args.quiet))
    new = identified_robot(robot, results, on, out)
    header = [
        "Robot file identified by `mrr identify` from the robot's own logs: friction and rotor_inertia per module,",
        "each module's `identification` block has their standard errors, what could not be told and why, and the",
        f"validation on the logs kept out ({', '.join(out) if out else 'none'}).",
        "Command: mrr " + " ".join(args.argv),
    ]
    text = dump_robot(new, args.out, "\n".join(header))
    parse_yaml(text, args.out)
    atomic_write_text(args.out, text)
    # read back as a user will: the written file must load
    load_robot_config(args.out)
    for mid, res in results.items():
        found, checked = res.identification, res.validation
        module = robot.module(mid)
        rows = []
        load = found.load_factors()
        for name, e in found.estimates.items():
            scale = 1.0 / module.gear_ratio if name == "M" else 1.0
            label = RECORD_NAMES.get(name, name)
            value, se, nominal = e.value * scale, e.std_error * scale, e.nominal * scale
            if name in ("G1", "G2"):
                # shown as the robot file holds them: g = G / Fc
                value, se = load[label]
                nominal = getattr(module.friction, label)
            rows.append(
                [
                    label,
                    f"{nominal:.5g}",
                    f"{value:.5g}",
                    "-" if e.refused else f"{se:.2g}",
                    "-" if e.refused else f"[{value - 1.96 * se:.5g}, {value + 1.96 * se:.5g}]",
                    f"{100 * (value / nominal - 1):+.1f} %" if nominal else "-",
                    UNITS[label],
                ]
            )
        print(
            f"module {mid}: {found.samples} samples ({found.effective_samples:.0f} independent), "
            f"residual {found.residual_rms:.3g} Nm rms, condition {found.condition:.3g}"
        )
        print_table(["parameter", "robot file", "identified", "std error", "95 % interval", "change", "unit"], rows)
        for name, e in found.estimates.items():
            if e.refused:
                print(f"  {RECORD_NAMES.get(name, name)} kept at the robot file's value: {e.refused}")
        if checked is not None:
            print(
                f"  validation on {checked.samples} held-out samples: |e| rms {checked.rms:.3g}, p99.9 "
                f"{checked.p999:.3g}, max {checked.max_abs:.3g} Nm (the fit's rms {checked.fit_rms:.3g}); "
                f"correlation time {checked.iat_ratio:.2f} x filtered white noise's"
            )
    print(f"written to {args.out}")
    if not out:
        print(
            "warning: no log kept out: the structural term is the fit's own residual; give two or more logs "
            "(the last is kept out) or --validate LOG",
            file=sys.stderr,
        )
    return 0


def _cmd_excite(args: argparse.Namespace) -> int:
    import numpy as np
    import yaml

    from module_agent.commissioning import design_excitation, excitation_table
    from mrr_contract.config import load_robot_config
    from mrr_contract.logs import atomic_write_text

    robot = load_robot_config(args.robot)
    if args.duration < args.period:
        raise UsageError(f"--duration {args.duration:g} is shorter than one --period ({args.period:g} s)")
    try:
        design = design_excitation(
            robot,
            period=args.period,
            harmonics=args.harmonics,
            max_velocity=args.max_velocity,
            max_acceleration=args.max_acceleration,
            range_fraction=args.range_fraction,
            seed=args.seed,
            progress=progress(args.quiet),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    t, table = excitation_table(design, args.duration, args.rate)
    ids = list(table)
    header = ["t"] + [f"{name}_{mid}" for mid in ids for name in ("q", "qd", "qdd")]
    cols = [t] + [x for mid in ids for x in table[mid]]
    lines = [
        f"# excitation of {robot.name} by mrr excite: a Fourier series per joint, base period {args.period:g} s, "
        f"{args.harmonics} harmonics each (of its own), starting at rest",
        "# columns: t [s], then per module q [rad], qd [rad/s], qdd [rad/s^2] (desired, joint side)",
        "# command: mrr " + " ".join(args.argv),
        ",".join(header),
    ]
    data = np.column_stack(cols)
    lines += [",".join(f"{v:.9g}" for v in row) for row in data]
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    if args.scenario:
        sines = {mid: t.model_dump(exclude_none=True) for mid, t in design.trajectories().items()}
        scenario = {
            "name": f"{robot.name}_excitation",
            "robot": str(Path(args.robot).resolve()) if args.robot else None,
            "duration": float(args.duration),
            "rate": float(args.rate),
            "trajectories": sines,
        }
        text = "# the excitation of mrr excite as a scenario's motion (mrr simulate --scenario)\n"
        text += yaml.safe_dump({k: v for k, v in scenario.items() if v is not None}, sort_keys=False, width=110)
        atomic_write_text(args.scenario, text)
    rows = []
    for mid in ids:
        q, qd, qdd = table[mid]
        rows.append(
            [
                mid,
                f"{design.condition[mid]:.3g}",
                f"[{q.min():.3f}, {q.max():.3f}]",
                f"{np.abs(qd).max():.3g}",
                f"{np.abs(qdd).max():.3g}",
                f"{100 * np.mean(np.abs(qd) < 0.3):.0f} %",
            ]
        )
    print_table(["module", "condition", "q [rad]", "max |qd| [rad/s]", "max |qdd| [rad/s^2]", "|qd| < 0.3"], rows)
    periods = math.floor(args.duration / args.period)
    print(f"{t.size} samples over {args.duration:g} s ({periods} periods) written to {args.out}")
    if args.scenario:
        print(f"the same motion as a scenario: {args.scenario}")
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "excite",
        help="design an excitation motion for identifying each module's friction",
        description="Design a periodic excitation per joint (a Fourier series optimized for the condition of the "
        "module's own regressor, within its joint range, velocity, acceleration and torque limits) and write it "
        "as a CSV of desired q, qd, qdd for a controller, and optionally as a scenario for `mrr simulate`.",
    )
    p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file (default: the paper's two-link robot)")
    p.add_argument("--out", required=True, type=out_file, metavar="EXCITE.csv", help="trajectory CSV to write")
    p.add_argument("--scenario", type=out_file, metavar="SCENARIO.yaml", help="also write it as a scenario")
    p.add_argument("--duration", type=positive, default=120.0, help="[s] (default 120: six periods)")
    p.add_argument("--period", type=positive, default=20.0, help="base period of the series [s] (default 20)")
    p.add_argument("--harmonics", type=nonnegative_int, default=5, help="harmonics per joint (default 5)")
    p.add_argument("--max-velocity", type=positive, default=2.0, help="[rad/s] (default 2)")
    p.add_argument("--max-acceleration", type=positive, default=8.0, help="[rad/s^2] (default 8)")
    p.add_argument("--range-fraction", type=fraction, default=0.8, help="share of each joint range used (default 0.8)")
    p.add_argument("--rate", type=positive, default=1000.0, help="samples per second in the CSV (default 1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the optimizer's random starts (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_excite)

    p = sub.add_parser(
        "identify",
        help="identify each module's friction and rotor inertia from its own logs",
        description="Fit each module's friction (B, Fc, Fs, Ftau of eq (4)) and rotor inertia to its own "
        "signals in the logs, on the detector's filtered model (eq 22-23, 32): instrumental variables, a "
        "covariance for coloured residuals, an excitation check that refuses what a log cannot tell, and a "
        "validation on logs kept out. Writes the robot file with the identified values and their standard errors.",
    )
    p.add_argument(
        "--samples", required=True, action="append", metavar="LOG", help="log (.csv, .csv.gz, .parquet, .mcap); repeat"
    )
    p.add_argument("--robot", metavar="ROBOT.yaml", help="robot file to start from (default: the paper's two-link)")
    p.add_argument("--out", required=True, type=out_file, metavar="ROBOT.yaml", help="identified robot file to write")
    p.add_argument(
        "--validate",
        action="append",
        metavar="LOG",
        help="log to validate on, not to fit (default: the last of two or more --samples); repeat",
    )
    p.add_argument("--modules", type=module_ids, metavar="1,2", help="only these modules (default: all)")
    p.add_argument(
        "--alpha", type=positive, default=1.0, help="the filter's gain of eq (19) (default 1, the detector's)"
    )
    p.add_argument("--beta", type=positive, default=10.0, help="its pole [1/s] (default 10, the detector's)")
    p.add_argument("--no-inertia", action="store_true", help="keep the robot file's rotor inertia")
    p.add_argument("--no-load", action="store_true", help="keep the robot file's load dependence g1, g2 (eq 6)")
    p.add_argument("--least-squares", action="store_true", help="plain least squares, no instrumental variables")
    p.add_argument(
        "--max-relative-error",
        type=positive,
        default=0.25,
        help="refuse a parameter whose standard error exceeds this share of its value (default 0.25)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_identify)
