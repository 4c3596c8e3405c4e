"""The paper's Section IV experiments: three actuator faults at t = 29 s on joint 1, then joint 2, and a fault-free run.

Each run simulates a scenario of ``configs/scenarios`` (closed loop, seeded noise; the runs of one robot,
duration and rate together, :func:`sim_bus.batch.simulate_batch`, which agrees with each run simulated alone),
writes its sample log (the CSV ``mrr detect`` reads), runs one detector per module on
it exactly as ``mrr detect`` does (the paper's settings, ``theta_hat(0)`` at +-30 %),
and scores every module: detected or not, detection time and delay, false alarms
before the onset. Figures follow the paper's Figs. 4-9: per module, left the filtered
torque and its estimate, middle ``e`` with the threshold over the whole run, right the
last 1.5 s.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from module_agent.offline import detect_log
from mrr_contract.config import DetectorConfig, default_config_path, load_detector_config, load_robot_config
from mrr_contract.errors import PlantDivergedError
from mrr_contract.logs import RESIDUAL_COLUMNS, SampleLog, write_residual_log, write_sample_log
from mrr_contract.scenario import ScenarioConfig, load_scenario
from sim_bus.batch import simulate_batch

from .scoring import score_module

__all__ = ["EXPERIMENTS", "RunRecord", "reproduce"]

# (run, scenario file): the fault-free run first, then the paper's order (Figs. 4-6 joint 1, 7-9 joint 2)
EXPERIMENTS = (
    ("fault_free", "scenarios/paper_fault_free.yaml"),
    ("free_swing_joint1", "scenarios/paper_free_swing_joint1.yaml"),
    ("ramp_joint1", "scenarios/paper_ramp_joint1.yaml"),
    ("saturation_joint1", "scenarios/paper_saturation_joint1.yaml"),
    ("free_swing_joint2", "scenarios/paper_free_swing_joint2.yaml"),
    ("ramp_joint2", "scenarios/paper_ramp_joint2.yaml"),
    ("saturation_joint2", "scenarios/paper_saturation_joint2.yaml"),
)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class RunRecord:
    """One module of one run (times in seconds, ``None`` where not detected)."""

    run: str
    fault: str
    faulty_module: int | None
    module: int
    onset: float | None
    detected: bool
    detection_time: float | None
    delay: float | None
    false_alarms_before_onset: int
    max_abs_e_before_onset: float
    t_c: float
    rho_c: float


def _figure(path: Path, title: str, res: dict[int, dict[str, F64]], onset: float | None) -> None:
    import matplotlib  # noqa: PLC0415 - plotting is optional and only here

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    mods = sorted(res)
    fig, axes = plt.subplots(len(mods), 3, figsize=(14, 3.2 * len(mods)), squeeze=False)
    for row, mid in enumerate(mods):
        r = res[mid]
        t, e, thr = r["t"], r["e"], r["threshold"]
        ax = axes[row][0]
        ax.plot(t, r["tau_f"], lw=0.8, label=r"$\tau_f$")
        ax.plot(t, r["tau_f_hat"], lw=0.8, ls="--", label=r"$\hat\tau_f$")
        ax.set_ylabel(f"joint {mid}\n[Nm]")
        ax.legend(loc="upper left", fontsize=8)
        for col, window in ((1, t >= t[0]), (2, t >= t[-1] - 1.5)):
            ax = axes[row][col]
            ax.plot(t[window], e[window], lw=0.8, label="e")
            ax.plot(t[window], thr[window], lw=0.8, color="tab:red", label="threshold")
            ax.plot(t[window], -thr[window], lw=0.8, color="tab:red")
            if onset is not None and t[window][0] <= onset:
                ax.axvline(onset, color="grey", ls=":", lw=1, label="fault onset")
            flagged = r["fault"][window].astype(bool)
            if flagged.any():
                t_det = t[window][np.argmax(flagged)]
                ax.axvline(t_det, color="black", ls="--", lw=1, label=f"flag at {t_det:.3f} s")
            ax.legend(loc="upper left", fontsize=8)
        if row == len(mods) - 1:
            for ax in axes[row]:
                ax.set_xlabel("t [s]")
    axes[0][0].set_title(r"filtered torque and estimate")
    axes[0][1].set_title("prediction error e and threshold")
    axes[0][2].set_title("last 1.5 s")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _markdown(records: Sequence[RunRecord]) -> str:
    header = ["run", "fault", "faulty module", "module", "detected", "detection time [s]", "delay [s]"]
    header += ["false alarms before onset", "max abs e before onset [Nm]", "rho_c [Nm]"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in records:
        det_t = f"{r.detection_time:.3f}" if r.detection_time is not None else "-"
        delay = f"{r.delay:.3f}" if r.delay is not None else "-"
        lines.append(
            f"| {r.run} | {r.fault} | {r.faulty_module if r.faulty_module is not None else '-'} | {r.module} | "
            f"{'yes' if r.detected else 'no'} | {det_t} | {delay} | {r.false_alarms_before_onset} | "
            f"{r.max_abs_e_before_onset:.4g} | {r.rho_c:.4g} |"
        )
    return "\n".join(lines)


def _simulate_together(
    runs: Sequence[str], scenarios: Sequence[ScenarioConfig], say: Callable[[str], None]
) -> list[SampleLog]:
    """Each scenario's sample log, the scenarios of one robot, duration and rate simulated as one batch."""
    groups: dict[tuple[str, float, float], list[int]] = {}
    for k, sc in enumerate(scenarios):
        groups.setdefault((str(sc.robot), sc.duration, sc.rate), []).append(k)
    logs: dict[int, SampleLog] = {}
    for members in groups.values():
        first = scenarios[members[0]]
        names = ", ".join(runs[k] for k in members)

        def report(frac: float, names: str = names) -> None:
            say(f"simulating {names}: {frac:4.0%}")

        res = simulate_batch([scenarios[k] for k in members], load_robot_config(first.robot), progress=report)
        for r, k in enumerate(members):
            if r in res.diverged:
                raise PlantDivergedError(f"{runs[k]}: {res.diverged[r]}")
            logs[k] = res.log(r)
    return [logs[k] for k in range(len(scenarios))]


def reproduce(
    out_dir: str | Path,
    detector: DetectorConfig | None = None,
    experiments: Sequence[tuple[str, str]] = EXPERIMENTS,
    figures: bool = True,
    progress: Callable[[str], None] | None = None,
    detector_source: str | None = None,
) -> list[RunRecord]:
    """Run the experiments and write ``results.md``, ``results.json``, figures and logs into ``out_dir``.

    ``detector`` replaces the paper's calibrated settings (``configs/detectors/paper.yaml``);
    ``detector_source`` names it in ``results.md``.
    """
    out = Path(out_dir)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    records: list[RunRecord] = []
    scenarios = [load_scenario(default_config_path(file)) for _run, file in experiments]
    logs = _simulate_together([run for run, _file in experiments], scenarios, say)
    for k, ((run, scenario_file), scenario) in enumerate(zip(experiments, scenarios, strict=True), start=1):
        robot = load_robot_config(scenario.robot)
        # the paper's own settings, by name (the shipped default is the study's best, docs/evaluation.md)
        cfg = detector or load_detector_config(default_config_path("detectors/paper.yaml"), robot=robot)
        fault = scenario.faults[0] if scenario.faults else None
        onset = fault.onset if fault else None
        log = logs[k - 1]
        write_sample_log(
            out / "logs" / f"{run}.csv.gz",
            log,
            comments=[f"mrr reproduce: scenario {scenario_file}, seed {scenario.seed}", f"fault: {fault}"],
        )
        say(f"[{k}/{len(experiments)}] {run}: detecting")
        rows, summaries = detect_log(log, robot, cfg)
        write_residual_log(out / "logs" / f"{run}.residuals.csv.gz", rows)
        cols = np.asarray(rows, dtype=np.float64)
        per_module: dict[int, dict[str, F64]] = {}
        for s in summaries:
            sel = cols[:, 1] == s.module
            r = {name: cols[sel, j] for j, name in enumerate(RESIDUAL_COLUMNS)}
            per_module[s.module] = r
            detected, t_det, false_alarms, max_e = score_module(r["t"], r["e"], r["fault"], onset, s.t_c)
            records.append(
                RunRecord(
                    run=run,
                    fault=fault.kind if fault else "none",
                    faulty_module=fault.module if fault else None,
                    module=s.module,
                    onset=onset,
                    detected=detected,
                    detection_time=t_det,
                    delay=(t_det - onset) if (t_det is not None and onset is not None) else None,
                    false_alarms_before_onset=false_alarms,
                    max_abs_e_before_onset=max_e,
                    t_c=s.t_c,
                    rho_c=s.rho_c,
                )
            )
        if figures:
            say(f"[{k}/{len(experiments)}] {run}: figure")
            title = f"{run}: " + (f"{fault.kind} on joint {fault.module} at t = {onset} s" if fault else "no fault")
            _figure(out / f"{run}.png", title, per_module, onset)
    (out / "results.json").write_text(json.dumps([asdict(r) for r in records], indent=2) + "\n", encoding="utf-8")
    used = (
        "the paper's settings and theta_hat(0) at +-30 % (`configs/detectors/paper.yaml`)"
        if detector is None
        else f"the settings of {detector_source or 'the given detector file'}"
    )
    (out / "results.md").write_text(
        "# Section IV reproduced\n\n"
        "Closed-loop simulation of the paper's two-link robot (`configs/scenarios/paper_*.yaml`), one detector per "
        f"module with {used}. "
        "Max |e| before onset is over the monitoring part (after t_c). Logs in `logs/` are in the `mrr detect` "
        "format.\n\n" + _markdown(records) + "\n",
        encoding="utf-8",
    )
    return records
