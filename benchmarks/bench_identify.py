"""Commissioning benchmark: `mrr identify` on designed excitation, in the model's class and outside it, and the
simulated plant's cost with its truth models (not a test: targets are reported, never asserted).

Run: ``./run bench`` (or ``python benchmarks/bench_identify.py [--quick] [--plants N]``). Writes its section of
``docs/benchmarks.md`` and the outside-the-class table of ``docs/realism.md``.

- **In the class**: ``--plants`` two-link plants (default 100), each its own truth drawn around the robot file
  (B, Fs, Ftau within 20 %, Fc, g1, g2 within 3 % as the study draws them, rotor inertia and link masses within
  10 %) and its own sensor noise, run for 120 s of `mrr excite`'s motion; each module identified (IDIM-IV).
  The rotors' coupling with the links (eq (13)) is off there: it is physics the module's model leaves out
  (module 2's rotor turns with link 1), so it is one of the conditions outside the class.
  Coverage: the share of parameters whose reported 95 % interval holds the truth (target >= 93 %); accuracy:
  the share of modules with B and Fc within 5 %, Fs and Ftau within 20 % (target: all).
- **Outside the class**: each truth model of sim_bus.truth on its own, a few plants each: what identification
  recovers (against the plant's eq (4) parameters at the reference temperature) and how far the validation
  residual (on a second, held-out run) is from filtered white noise.
- **The plant's cost**: simulated seconds per wall second, in class and with each truth model.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._report import header, publish, verdict, write_section  # noqa: E402
from module_agent.commissioning import design_excitation, nominal_of, signals_of  # noqa: E402
from module_agent.core.identification import IdentificationSettings, identify, validate  # noqa: E402
from mrr_contract.config import RobotConfig, default_config_path, load_robot_config  # noqa: E402
from mrr_contract.realism import RealismConfig  # noqa: E402
from mrr_contract.scenario import (  # noqa: E402
    FrictionScale,
    ModuleTruth,
    NoiseConfig,
    PlantConfig,
    ScenarioConfig,
    TrajectoryConfig,
)
from sim_bus.batch import simulate_batch  # noqa: E402

ROBOT = "robots/paper_two_link.yaml"
DURATION = 120.0  # [s] of designed excitation per plant (the "at most 2 minutes")
# sub-steps per sample: the plant's friction at each sub-step's predicted midpoint velocity leaves no lag that
# reads as inertia (it read -0.9 % on M at 4 sub-steps, -0.2 % at 16 before: sim_bus.chain.midpoint_velocities);
# the noise-free fit's M moved by 0.02 % between 16 and 64 sub-steps (measured), a third of its standard error
SUBSTEPS = 16
PARAMS = ("M", "B", "Fc", "Fs", "Ftau", "G1", "G2")
# the rotors' coupling with the links (eq (13)), on in every condition but the class itself
COUPLED = "the rotors' coupling with the links, eq (13) (the study's plant)"
CONDITIONS: dict[str, dict[str, Any]] = {
    "in class (eq (4)-(6))": {},
    COUPLED: {},
    "LuGre, presliding 2e-4 rad, Stribeck exponent 1": {
        "friction": {"model": "lugre", "presliding": 2e-4, "stribeck_shape": 1.0}
    },
    "viscous warm-up, cold start -25 K (B x1.49 at t = 0), 60 s": {
        "thermal": {"start": -25.0, "warm_up": 60.0, "coulomb": 0.0}
    },
    "ripple 0.2 Fc (2 per wave-generator rev) + 0.1 Fc (1 per output rev)": {
        "ripple": {"wave_generator": 0.2, "output": 0.1, "wave_generator_phase": 1.0}
    },
    "torque constant 0.95": {"actuator": {"torque_constant": 0.95}},
    "torque sensor gain 1.02, offset 2 mNm": {"torque_sensor": {"gain": 1.02, "offset": 0.002}},
    "encoder, 2^14 counts per motor revolution": {"encoder": {"counts": 16384}},
    "stamps: 20 us jitter, 1 % lost": {"timing": {"jitter": 2e-5, "drop": 0.01}},
}


def excitation(robot: RobotConfig) -> dict[int, TrajectoryConfig]:
    design = design_excitation(robot, period=20.0, harmonics=5, max_velocity=2.0, max_acceleration=8.0, seed=0)
    return design.trajectories()


def draw_truth(rng: np.random.Generator, ids: list[int]) -> dict[int, ModuleTruth]:
    def f(spread: float) -> float:
        return float(rng.uniform(1.0 - spread, 1.0 + spread))

    return {
        m: ModuleTruth(
            rotor_inertia=f(0.1),
            friction=FrictionScale(B=f(0.2), Fc=f(0.03), Fs=f(0.2), Ftau=f(0.2), g1=f(0.03), g2=f(0.03)),
            link_mass=f(0.1),
        )
        for m in ids
    }


def true_values(robot: RobotConfig, truth: dict[int, ModuleTruth]) -> dict[int, dict[str, float]]:
    out = {}
    for m in robot.modules:
        t, fr = truth[m.id], m.friction
        out[m.id] = {
            "M": m.rotor_inertia * t.rotor_inertia * m.gear_ratio,
            "B": fr.B * t.friction.B,
            "Fc": fr.Fc * t.friction.Fc,
            "Fs": fr.Fs * t.friction.Fs,
            "Ftau": fr.Ftau * t.friction.Ftau,
            # eq (6)'s load terms as identified: G1 = Fc g1, G2 = Fc g2
            "G1": fr.Fc * t.friction.Fc * fr.g1 * t.friction.g1,
            "G2": fr.Fc * t.friction.Fc * fr.g2 * t.friction.g2,
        }
    return out


def scenarios(
    robot: RobotConfig,
    path: str,
    traj: dict[int, TrajectoryConfig],
    count: int,
    seed: int,
    realism: dict[str, Any],
    coupling: bool = False,
) -> tuple[list[ScenarioConfig], list[dict[int, ModuleTruth]]]:
    rng = np.random.default_rng(seed)
    ids = [m.id for m in robot.modules]
    out, truths = [], []
    for k in range(count):
        truth = draw_truth(rng, ids)
        noise = NoiseConfig(velocity=float(rng.uniform(0.5e-3, 2e-3)), torque=float(rng.uniform(0.5e-3, 2e-3)))
        plant = PlantConfig(
            modules=truth, realism=RealismConfig.model_validate(realism) if realism else None, coupling=coupling
        )
        out.append(
            ScenarioConfig(
                name=f"plant {k}",
                robot=path,
                duration=DURATION,
                seed=int(rng.integers(2**31 - 1)),
                substeps=SUBSTEPS,
                noise=noise,
                trajectories=traj,
                plant=plant,
            )
        )
        truths.append(truth)
    return out, truths


def identify_one(job: tuple[Any, ...]) -> dict[str, Any]:
    """One module of one plant: identification on the fit log, validation on the held-out one (a worker's job)."""
    robot_path, mid, fit_log, held_log, beta = job
    robot = load_robot_config(robot_path)
    nom = nominal_of(robot.module(mid))
    settings = IdentificationSettings(beta=beta)
    found = identify(signals_of(fit_log, mid), nom, settings)
    out: dict[str, Any] = {
        "estimates": {k: (e.value, e.std_error, e.refused) for k, e in found.estimates.items()},
        "fit_rms": found.residual_rms,
    }
    if held_log is not None:
        v = validate(signals_of(held_log, mid), nom, found)
        out |= {"val_rms": v.rms, "val_p999": v.p999, "val_iat": v.iat_ratio}
    return out


# runs simulated together: the batch's cost is its sub-steps' (numpy over the runs), so conditions share batches
BATCH = 48


def _simulate_all(robot: RobotConfig, scs: list[ScenarioConfig]) -> list[Any]:
    """Every run's log, batched by the plant's coupling (one setting per batch)."""
    logs: list[Any] = [None] * len(scs)
    for coupling in (False, True):
        idx = [k for k, sc in enumerate(scs) if sc.plant.coupling == coupling]
        for c in range(0, len(idx), BATCH):
            part = idx[c : c + BATCH]
            res = simulate_batch([scs[k] for k in part], robot)
            for r, k in enumerate(part):
                logs[k] = res.log(r)
            done = sum(log is not None for log in logs)
            print(f"  simulated {done}/{len(scs)}", file=sys.stderr, flush=True)
    return logs


def run_conditions(
    robot: RobotConfig, path: str, traj: dict[int, TrajectoryConfig], conditions: list[tuple[Any, ...]],
    pool: ProcessPoolExecutor,
) -> tuple[dict[str, list[dict[str, Any]]], float]:  # fmt: skip
    """Each condition ``(name, plants, seed, realism, validate_runs, coupling)``: its plants simulated (and as
    many held-out runs when ``validate_runs``), every module identified. Returns the rows per condition and the
    simulated seconds per wall second."""
    scs: list[ScenarioConfig] = []
    held: list[ScenarioConfig] = []
    meta: list[tuple[str, dict[int, ModuleTruth], int | None]] = []
    for name, plants, seed, realism, validate_runs, coupling in conditions:
        runs, truths = scenarios(robot, path, traj, plants, seed, realism, coupling)
        for sc, truth in zip(runs, truths, strict=True):
            h = None
            if validate_runs:
                h = len(held)
                held.append(sc.model_copy(update={"seed": sc.seed + 1, "duration": 60.0}))
            scs.append(sc)
            meta.append((name, truth, h))
    t0 = time.perf_counter()
    logs = _simulate_all(robot, scs)
    held_logs = _simulate_all(robot, held) if held else []
    rate = sum(sc.duration for sc in scs + held) / (time.perf_counter() - t0)
    jobs = [
        (path, m.id, logs[k], None if (h := meta[k][2]) is None else held_logs[h], 10.0)
        for k in range(len(scs))
        for m in robot.modules
    ]
    # in order, with a line every tenth of them: the identifications are most of the benchmark's time
    results = []
    every = max(1, len(jobs) // 10)
    for i, res in enumerate(pool.map(identify_one, jobs), start=1):
        results.append(res)
        if i % every == 0 or i == len(jobs):
            print(f"  identified {i}/{len(jobs)} modules", file=sys.stderr, flush=True)
    rows: dict[str, list[dict[str, Any]]] = {c[0]: [] for c in conditions}
    counts: dict[str, int] = {}
    j = 0
    for name, truth, _ in meta:
        k = counts.get(name, 0)
        counts[name] = k + 1
        for m in robot.modules:
            rows[name].append({"plant": k, "module": m.id, "truth": true_values(robot, truth)[m.id], **results[j]})
            j += 1
    return rows, rate


def coverage(rows: list[dict[str, Any]]) -> dict[str, tuple[int, int]]:
    out = {}
    for p in PARAMS:
        inside = total = 0
        for r in rows:
            value, se, refused = r["estimates"][p]
            if refused:
                continue
            total += 1
            inside += abs(value - r["truth"][p]) <= 1.959963984540054 * se
        out[p] = (inside, total)
    return out


def z_rows(rows: list[dict[str, Any]]) -> list[str]:
    """Per module and parameter: z's mean and deviation over plants, and the mean relative error."""
    out = []
    for m in sorted({r["module"] for r in rows}):
        for p in PARAMS:
            got = [r for r in rows if r["module"] == m and not r["estimates"][p][2] and r["estimates"][p][1] > 0]
            if len(got) < 2:
                continue
            z = [(r["estimates"][p][0] - r["truth"][p]) / r["estimates"][p][1] for r in got]
            rel = [r["estimates"][p][0] / r["truth"][p] - 1.0 for r in got if r["truth"][p] != 0.0]
            mean_rel = f"{100 * statistics.fmean(rel):+.3f} %" if rel else "-"
            out.append(f"| {m} | {p} | {statistics.fmean(z):+.2f} | {statistics.stdev(z):.2f} | {mean_rel} |")
    return out


def rel_err(rows: list[dict[str, Any]], p: str) -> list[float]:
    return [abs(r["estimates"][p][0] / r["truth"][p] - 1.0) for r in rows]


def cost_rows(quick: bool) -> list[str]:
    """Simulated seconds per wall second, batch of 16 two-link runs and one Panda run, per truth model."""
    from sim_bus.simulate import simulate

    lines = ["| truth | two-link, 16 runs at once | Panda, one run |", "|---|---|---|"]
    two = str(default_config_path(ROBOT))
    panda = str(default_config_path("robots/panda.yaml"))
    robot_two, robot_panda = load_robot_config(two), load_robot_config(panda)
    every: dict[str, Any] = {}
    for r in CONDITIONS.values():
        every |= r
    dur_two, dur_panda = (3.0, 1.0) if quick else (20.0, 5.0)
    for name, realism in [*((k, v) for k, v in CONDITIONS.items() if k != COUPLED), ("all of them", every)]:
        # (coupled in every row: the study's plant)
        plant = PlantConfig(realism=RealismConfig.model_validate(realism) if realism else None)
        scs = [ScenarioConfig(name=str(k), robot=two, duration=dur_two, seed=k, plant=plant) for k in range(16)]
        t0 = time.perf_counter()
        simulate_batch(scs, robot_two)
        r_two = 16 * dur_two / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        simulate(ScenarioConfig(robot=panda, duration=dur_panda, seed=1, plant=plant), robot_panda)
        r_panda = dur_panda / (time.perf_counter() - t0)
        lines.append(f"| {name} | {r_two:.1f} | {r_panda:.2f} |")
        print(f"  cost: {name}: {r_two:.1f}, {r_panda:.2f}", file=sys.stderr, flush=True)
    return lines


def command_args(args: argparse.Namespace) -> str:
    """The options a run was given, as its command line has them."""
    if args.quick:
        return " --quick"
    extra = [
        f" --plants {args.plants}" if args.plants != 100 else "",
        f" --outside {args.outside}" if args.outside != 4 else "",
    ]
    return "".join(extra)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few plants (a smoke run)")
    ap.add_argument("--plants", type=int, default=100, help="in-class plants (default 100)")
    ap.add_argument("--outside", type=int, default=4, help="plants per outside-the-class condition (default 4)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.md"))
    ap.add_argument("--realism-doc", default=str(ROOT / "docs" / "realism.md"))
    args = ap.parse_args()
    plants, outside = (6, 2) if args.quick else (args.plants, args.outside)
    path = str(default_config_path(ROBOT))
    robot = load_robot_config(path)
    print("designing the excitation ...", file=sys.stderr, flush=True)
    traj = excitation(robot)
    t_start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        print(f"in class: {plants} plants, and {outside} per condition outside it ...", file=sys.stderr, flush=True)
        conditions: list[tuple[Any, ...]] = [("in class", plants, 2026, {}, False, False)]
        conditions += [(name, outside, 77, realism, True, name == COUPLED) for name, realism in CONDITIONS.items()]
        found, rate = run_conditions(robot, path, traj, conditions, pool)
        rows = found.pop("in class")
        outside_rows = found
        cov = coverage(rows)
        inside = sum(c[0] for c in cov.values())
        total = sum(c[1] for c in cov.values())
        share = inside / total if total else math.nan
        accurate = [
            r
            for r in rows
            if abs(r["estimates"]["B"][0] / r["truth"]["B"] - 1) <= 0.05
            and abs(r["estimates"]["Fc"][0] / r["truth"]["Fc"] - 1) <= 0.05
            and abs(r["estimates"]["Fs"][0] / r["truth"]["Fs"] - 1) <= 0.2
            and abs(r["estimates"]["Ftau"][0] / r["truth"]["Ftau"] - 1) <= 0.2
        ]
    wall = time.perf_counter() - t_start
    print("the plant's cost ...", file=sys.stderr, flush=True)
    cost = cost_rows(args.quick)

    lines = [
        *header("Commissioning: `mrr identify` on `mrr excite`'s motion", "bench_identify.py", args.quick),
        f"Command: `python benchmarks/bench_identify.py{command_args(args)}`.",
        f"{plants} two-link plants in the model's class (eq (4)-(6) as the truth, every factor drawn: B, Fs, Ftau",
        "+-20 %, Fc, g1, g2 +-3 %, rotor inertia and link mass +-10 %; velocity and torque noise 0.5-2 mrad/s, mNm),",
        f"each {DURATION:.0f} s of the designed excitation (period 20 s, 5 harmonics per joint, |qd| <= 2 rad/s),",
        f"{SUBSTEPS} sub-steps per sample, without the rotors' coupling (eq (13), outside the class: docs/realism.md);",
        "every module identified by IDIM-IV, SIMEX for the load terms, a Newey-West covariance.",
        f"Every condition's runs simulated together (up to {BATCH} a batch) at {rate:.1f} s per wall second; the whole benchmark took {wall / 60:.1f} min.",
        "",
        "| parameter | inside its 95 % interval | median |error| | 95th percentile |error| |",
        "|---|---|---|---|",
    ]
    for p in PARAMS:
        i, n = cov[p]
        errs = rel_err(rows, p)
        lines.append(
            f"| {p} | {i}/{n} ({100 * i / max(n, 1):.1f} %) | {100 * statistics.median(errs):.3f} % | "
            f"{100 * float(np.quantile(errs, 0.95)):.3f} % |"
        )
    lines += [
        "",
        "Bias or scatter: per module, the mean and the standard deviation over plants of z = (estimate - truth) /",
        "standard error (an honest interval: mean 0, deviation 1), and the mean relative error:",
        "",
        "| module | parameter | mean z | sd z | mean error |",
        "|---|---|---|---|---|",
        *z_rows(rows),
        "",
        "| target | measured | |",
        "|---|---|---|",
        f"| >= 93 % of the parameters inside their 95 % interval | {100 * share:.1f} % ({inside}/{total}) | "
        f"{verdict(share >= 0.93)} |",
        f"| B and Fc within 5 %, Fs and Ftau within 20 %, from {DURATION:.0f} s | {len(accurate)}/{len(rows)} modules | "
        f"{verdict(len(accurate) == len(rows))} |",
        "",
        "The plant's cost, simulated seconds per wall second (4 sub-steps unless the springs ask for more):",
        "",
        *cost,
        "",
    ]
    publish(args.out, "identify", lines)

    table = [
        "| truth | B error | Fc error | Fs error | Ftau error | M error | validation rms [Nm] | "
        "correlation time / white's |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, rs in outside_rows.items():

        def med(p: str, rs: list[dict[str, Any]] = rs) -> str:
            vals = [r["estimates"][p][0] / r["truth"][p] - 1.0 for r in rs if not r["estimates"][p][2]]
            return f"{100 * statistics.median(vals):+.2f} %" if vals else "refused"

        val = statistics.median(r["val_rms"] for r in rs)
        iat = statistics.median(r["val_iat"] for r in rs)
        table.append(
            f"| {name} | {med('B')} | {med('Fc')} | {med('Fs')} | {med('Ftau')} | {med('M')} | {val:.3g} | {iat:.2f} |"
        )
    doc = Path(args.realism_doc)
    write_section(
        doc,
        "identify-outside",
        [
            f"Measured by `python benchmarks/bench_identify.py{command_args(args)}` "
            f"({time.strftime('%Y-%m-%d')}): {outside} two-link plants per row, each identified on {DURATION:.0f} s of",
            "`mrr excite`'s motion and validated on 60 s more; medians over plants and modules. Errors are against",
            "the plant's eq (4) parameters at the reference temperature (what a robot file would hold); validation",
            "on every sample, near standstill too (what a detector sees).",
            "",
            *table,
        ],
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
