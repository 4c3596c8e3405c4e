"""The evaluation study behind ``mrr evaluate``: every detector on runs the calibration never saw.

Per robot of the study (:mod:`mrr_contract.study`), from one seed (:mod:`experiments.draw`):

0. **Commissioning** (a robot drawn as ``instances`` with ``commissioning``): each instance's robot file
   identified from its own excitation (:mod:`experiments.commissioning`), written to ``commissioning/``;
   that instance's detectors know it, its controller the shipped file.
1. **Calibration.** Fault-free runs of their own draw (per instance, for a robot drawn as instances); each
   candidate detector gets each module's ``t_c`` and ``rho_c`` from them exactly as ``mrr calibrate`` does
   (:func:`module_agent.offline.calibrate_runs`), and each module's reference torque ``tau_ref`` (95th
   percentile of ``|tau_cmd|``) sizes the faults.
2. **Report.** Fault-free runs (at least the study's hours of monitoring) and fault runs, other motions,
   payloads, model errors and noise: each candidate, calibrated, runs over the same samples and is
   scored per module (:mod:`experiments.metrics`).

The runs are simulated many at a time (:func:`sim_bus.batch.simulate_batch`) and the per-module detectors
run in their batch forms over all of a batch's modules at once; batches go to spawned worker processes.
Everything lands in the output folder as it is done (``draw.json``, ``commissioning.json`` with the robot files in
``commissioning/``, ``calibration.json``, ``runs.jsonl``),
so a study that stops resumes where it stopped; ``results.json`` and the report come at the end.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from module_agent.commissioning import dump_robot
from module_agent.compiled import batch_detector
from module_agent.core import acceleration_residuals
from module_agent.factory import PER_MODULE, detector_params, module_model
from module_agent.offline import calibrate_runs
from mrr_contract.config import (
    DetectorConfig,
    DetectorSettings,
    HoldoutRecord,
    RobotConfig,
    dump_detector_config,
    load_detector_config,
    load_robot_config,
)
from mrr_contract.errors import ConfigError, StudyError
from mrr_contract.scenario import ScenarioConfig
from mrr_contract.study import StudyConfig
from sim_bus.batch import BatchResult, simulate_batch
from sim_bus.chain import build_chain

from .commissioning import commission
from .diagnosis import aggregate_attribution, aggregate_diagnosis, attribute_records, diagnose_run
from .draw import REPORT_ROLES, RunSpec, draw_study, scenario_of, unit_of
from .matched import matched_rates
from .metrics import GRACE, aggregate, score_lanes
from .momentum import observer_friction, observer_residuals
from .shipping import ship_decision

__all__ = ["candidate_configs", "detector_residuals", "recommend", "run_study"]

F64 = NDArray[np.float64]
# false alarms per hour the detectors are compared at (issue 21: a shipped detector's 95 % bound at most 0.5 pooled,
# 1.5 in each condition)
MATCHED_RATES = (0.0, 0.5, 1.5)
Progress = Callable[[str], None]

# samples x runs x modules of one batch: ~10 arrays of this many float64 live at once in a worker (~2 GB)
BATCH_ELEMENTS = 24_000_000
MAX_BATCH = 64
# instances commissioned in one task (their excitation and validation runs simulated together)
COMMISSIONING_CHUNK = 8


def candidate_configs(study: StudyConfig) -> dict[str, DetectorConfig]:
    """Each candidate's uncalibrated detector file: its base file's defaults with its settings over them."""
    out = {}
    for name, cand in study.candidates.items():
        base = load_detector_config(cand.base)
        merged = {**base.defaults.model_dump(exclude_unset=True), **cand.settings}
        if "theta_hat0" in cand.settings:
            merged.pop("theta_hat0_scale", None)
        if "theta_hat0_scale" in cand.settings:
            merged.pop("theta_hat0", None)
        try:
            defaults = DetectorSettings.model_validate(merged)
        except ValueError as exc:
            raise StudyError(f"candidate {name!r}: {exc}") from None
        out[name] = DetectorConfig(defaults=defaults, modules=base.modules)
    return out


def _kind(config: DetectorConfig, robot: RobotConfig) -> str:
    kinds = {config.settings_for(m.id).detector for m in robot.modules}
    if len(kinds) != 1:
        raise StudyError(f"a candidate runs one detector kind on every module (has {sorted(kinds)})")
    return kinds.pop()


def detector_residuals(
    config: DetectorConfig, robot: RobotConfig, res: BatchResult, calibrating: bool = False
) -> tuple[F64, F64 | None]:
    """``(e, b)`` of every module of every run of ``res``, ``(T, R, n)`` [Nm]: ``b`` is eq (30)'s bound (or none).

    With ``calibrating``, ``t_c`` and ``rho_c`` need not be set (what :func:`calibrate_runs` is given).
    """
    T, R, n = res.q.shape
    kind = _kind(config, robot)
    cols = {name: getattr(res, name) for name in ("q", "qd", "tau_s", "tau_cmd")}
    if res.diverged:  # a stopped run's NaN samples: zeros for the detectors (its scores are dropped)
        cols = {name: array.copy() for name, array in cols.items()}
        for r in res.diverged:
            for array in cols.values():
                array[:, r] = 0.0
    if kind == "momentum":
        s0 = config.settings_for(robot.modules[0].id)
        e = observer_residuals(
            build_chain(robot),
            observer_friction(robot, config),
            s0.observer_gain,
            res.t[:, None, None],
            cols["q"],
            cols["qd"],
            cols["tau_cmd"],
            cols["tau_s"],
        )
        return e, None
    overrides: dict[str, object] = {"t_c": 0.0, "rho_c": math.inf, "threshold": "fixed"} if calibrating else {}
    models = [module_model(m) for m in robot.modules] * R
    params = [detector_params(config.settings_for(m.id), m, **overrides) for m in robot.modules] * R
    t = np.broadcast_to(res.t[:, None], (T, R * n))
    flat = [cols[name].reshape(T, R * n) for name in ("qd", "tau_s", "tau_cmd")]
    if kind == "acceleration":
        e, _ = acceleration_residuals(models, params, t, *flat)
        return e.reshape(T, R, n), None
    # the compiled batch form (numba, a dependency) (held equal to 1e-12 by a test)
    out = batch_detector(models, params).run(t, *flat, outputs=("e", "bound") if kind == "bounded" else ("e",))
    bound = out["bound"].reshape(T, R, n) if kind == "bounded" else None
    return out["e"].reshape(T, R, n), bound


@dataclass(frozen=True)
class _CommissioningTask:
    robot_key: str
    robot_path: str
    runs: list[tuple[RunSpec, RunSpec]]
    study: StudyConfig
    folder: str  # where the robot files go (their URDF's path is written relative to it)


def _robot_file(folder: str | Path, unit: str) -> Path:
    """Where instance ``unit``'s commissioned robot file goes (``robot#k`` -> ``robot.k.yaml``)."""
    return Path(folder) / f"{unit.replace('#', '.')}.yaml"


def _commission(task: _CommissioningTask) -> list[dict[str, Any]]:
    """The instances' robot files identified from their excitation runs: per instance its YAML text and, per
    module, each identified value beside the drawn truth's eq (4)-(6) value and its standard error."""
    t0 = time.perf_counter()
    robot = load_robot_config(task.robot_path)
    how = task.study.robots[task.robot_key].commissioning
    assert how is not None  # only robots with commissioning get a task
    done = commission(robot, task.runs, how, task.study.rate)
    out: list[dict[str, Any]] = []
    for (excitation, _), (unit, got) in zip(task.runs, done.items(), strict=True):
        modules = {}
        for m, found in zip(robot.modules, got.robot.modules, strict=True):
            truth = excitation.plant.modules.get(m.id)
            scale = truth.friction.model_dump() if truth is not None else {}
            record = found.identification
            se = record.std_error if record is not None else {}
            # a parameter the excitation could not tell keeps the robot file's value (mrr identify's refusal)
            refused = set(record.refused) if record is not None else set()
            row = {
                name: {
                    "value": float(getattr(found.friction, name)),
                    "truth": float(getattr(m.friction, name)) * scale.get(name, 1.0),
                    "std_error": float(se.get(name, 0.0)),
                    "refused": name in refused,
                }
                for name in ("B", "Fc", "Fs", "Ftau")
            }
            row["rotor_inertia"] = {
                "value": found.rotor_inertia,
                "truth": m.rotor_inertia * (truth.rotor_inertia if truth is not None else 1.0),
                "std_error": float(se.get("rotor_inertia", 0.0)),
                "refused": "rotor_inertia" in refused,
            }
            modules[str(m.id)] = row
        out.append(
            {
                "unit": unit,
                "robot": task.robot_key,
                "condition": excitation.condition,
                "text": dump_robot(
                    got.robot,
                    _robot_file(task.folder, unit),
                    f"{unit}: identified by mrr evaluate's commissioning from {excitation.id} (draw.json)",
                ),
                "modules": modules,
            }
        )
    seconds = time.perf_counter() - t0
    for rec in out:
        rec["seconds"] = seconds / len(out)
    return out


@dataclass(frozen=True)
class _CalibratedUnit:
    """One unit to calibrate (a robot, or instance ``robot#k``): its calibration runs and the robot file its detectors
    know (its commissioned one, else ``None``: the robot's own)."""

    unit: str
    specs: list[RunSpec]
    model_path: str | None = None


@dataclass(frozen=True)
class _CalibrationTask:
    """Units of one robot calibrated together: their runs simulated in one batch, each unit calibrated on its own."""

    robot_key: str
    robot_path: str
    units: list[_CalibratedUnit]
    study: StudyConfig
    candidates: dict[str, DetectorConfig]


_TIMING = (
    "the draw has the timing truth (stamp jitter, lost samples), which the study does not take yet; leave `timing` "
    "out of the robot's realism and conditions"
)


def _simulated(scenarios: list[ScenarioConfig], robot: RobotConfig, key: str) -> BatchResult:
    """The runs, as the study reads them: every sample on the grid (the truth's stamp jitter and lost samples
    are not yet taken: a study that draws them is refused, not silently run without them)."""
    res = simulate_batch(scenarios, robot)
    if res.stamps is not None:
        raise StudyError(f"{key}: {_TIMING}")
    return res


def _calibrate(task: _CalibrationTask) -> list[dict[str, Any]]:
    """The units' calibration runs simulated (together), every candidate calibrated on each unit's own runs with the
    unit's robot file, and each unit's ``tau_ref``: one record per unit."""
    t0 = time.perf_counter()
    robot = load_robot_config(task.robot_path)
    specs = [s for u in task.units for s in u.specs]
    all_runs = _simulated([scenario_of(s, task.study, {}) for s in specs], robot, task.robot_key)
    out = []
    start = 0
    for u in task.units:
        res = all_runs.select(range(start, start + len(u.specs)))
        start += len(u.specs)
        if res.diverged:
            raise StudyError(f"{u.unit}: calibration run(s) diverged: {sorted(res.diverged.values())}")
        out.append(_calibrate_unit(task, robot, u, res))
    seconds = time.perf_counter() - t0
    for rec in out:
        rec["seconds"] = seconds / len(out)
    return out


def _calibrate_unit(task: _CalibrationTask, robot: RobotConfig, u: _CalibratedUnit, res: BatchResult) -> dict[str, Any]:
    """One unit's candidates calibrated on its simulated calibration runs ``res``."""
    model = load_robot_config(u.model_path) if u.model_path else robot
    ids = [m.id for m in robot.modules]
    tau_ref = {m: float(np.percentile(np.abs(res.tau_cmd[:, :, j]), 95)) for j, m in enumerate(ids)}
    limits = np.array([m.torque_limit or np.inf for m in robot.modules])
    limited = float(np.mean(np.abs(res.applied) >= limits * (1 - 1e-12)))
    configs = {}
    t_rel = res.t - res.t[0]
    for name, base in task.candidates.items():
        e, b = detector_residuals(base, model, res, calibrating=True)
        cover = np.abs(e) if b is None else np.maximum(np.abs(e) - b, 0.0)
        runs = {m: [(t_rel, cover[:, r, j]) for r in range(len(u.specs))] for j, m in enumerate(ids)}
        # the study's floor on rho_c, the same for every candidate (or each detector's own)
        floor = task.study.rho_floor
        cal = calibrate_runs(
            runs,
            base,
            [s.id for s in u.specs],
            margin=task.study.margin,
            floor=floor,
            tail_hours=task.study.candidates[name].tail_hours,
        )
        configs[name] = cal.model_dump(mode="json", exclude_none=True)
    return {
        "robot": task.robot_key,
        "unit": u.unit,
        "runs": [s.id for s in u.specs],
        # the robot file the detectors knew: the instance's commissioned one, or none (the robot's own)
        "model": u.model_path,
        "tau_ref": {str(m): v for m, v in tau_ref.items()},
        "limited_share": limited,
        "configs": configs,
    }


@dataclass(frozen=True)
class _UnitDetectors:
    """What a unit's report runs are scored with: its calibrated candidates, its ``tau_ref`` [Nm] (the faults' sizes
    are relative to it) and the robot file its detectors know (``None``: the robot's own)."""

    candidates: dict[str, DetectorConfig]
    tau_ref: dict[int, float]
    model_path: str | None = None


@dataclass(frozen=True)
class _BatchTask:
    """Report runs of one robot and role, simulated together whatever their unit, each scored with its unit's."""

    robot_key: str
    robot_path: str
    specs: list[RunSpec]
    study: StudyConfig
    units: dict[str, _UnitDetectors]


def _none_if_nan(values: Iterable[float]) -> list[float | None]:
    return [None if math.isnan(v) else float(v) for v in values]


def _evaluate(task: _BatchTask) -> list[dict[str, Any]]:
    """A batch of report runs simulated together and scored, each with its unit's candidates: one record per run."""
    t0 = time.perf_counter()
    robot = load_robot_config(task.robot_path)
    ids = [m.id for m in robot.modules]
    study = task.study
    scenarios = [scenario_of(s, study, task.units[unit_of(s)].tau_ref) for s in task.specs]
    res = _simulated(scenarios, robot, task.robot_key)
    R = len(scenarios)
    onset = np.array([s.fault.onset if s.fault else math.inf for s in task.specs])
    end = np.array([s.fault.end + GRACE if s.fault and s.fault.end is not None else math.inf for s in task.specs])
    limits = np.array([m.torque_limit or np.inf for m in robot.modules])
    records: list[dict[str, Any]] = []
    windows: list[tuple[Any, int] | None] = []  # per run: the fault's first second and the faulty module's index
    for r, spec in enumerate(task.specs):
        f = spec.fault
        rec: dict[str, Any] = {
            "id": spec.id,
            "robot": spec.robot,
            "role": spec.role,
            "instance": spec.instance,
            "condition": spec.condition,
            "diverged": res.diverged.get(r),
            "fault": None,
            "effect": None,
            "detectors": {},
            # payloads picked up or released while the run goes on (a change the detector must ride through)
            "payload_events": sum(
                int(0.0 < p.at < spec.duration) + int(p.until is not None and p.until < spec.duration)
                for p in spec.plant.payloads
            ),
        }
        before = res.t < onset[r]
        rec["limited_share"] = float(np.mean(np.abs(res.applied[before, r]) >= limits * (1 - 1e-12)))
        if f is not None:
            sc_fault = scenarios[r].faults[0]
            rec["fault"] = {**f.model_dump(), "absolute": sc_fault.model_dump(exclude_none=True)}
            if spec.second is not None:
                # a two-fault run's second real fault (experiments.diagnosis.aggregate_attribution)
                sc_second = scenarios[r].faults[1]
                rec["second"] = {**spec.second.model_dump(), "absolute": sc_second.model_dump(exclude_none=True)}
            j = ids.index(f.module)
            stop = min(onset[r] + 1.0, end[r], spec.duration)
            window = (res.t >= onset[r]) & (res.t < stop)
            if window.any() and r not in res.diverged:
                rec["effect"] = float(np.mean(np.abs(res.tau_cmd[window, r, j] - res.applied[window, r, j])))
                windows.append((window, j))
            else:
                windows.append(None)
        else:
            windows.append(None)
        records.append(rec)
    members: dict[str, list[int]] = {}
    for r, spec in enumerate(task.specs):
        members.setdefault(unit_of(spec), []).append(r)
    for unit, idx in members.items():
        detectors = task.units[unit]
        model = load_robot_config(detectors.model_path) if detectors.model_path else robot
        _score(
            res.select(idx),
            [records[r] for r in idx],
            [windows[r] for r in idx],
            onset[idx],
            end[idx],
            detectors.candidates,
            model,
            study,
        )
    seconds = time.perf_counter() - t0
    for rec in records:
        rec["seconds"] = seconds / R
    return records


def _score(
    res: BatchResult,
    records: list[dict[str, Any]],
    windows: list[tuple[Any, int] | None],
    onset: F64,
    end: F64,
    candidates: dict[str, DetectorConfig],
    model: RobotConfig,
    study: StudyConfig,
) -> None:
    """Runs of one unit (``res``, their ``records``) scored for each of the unit's candidates, into the records."""
    ids = res.module_ids
    R, n = len(records), len(ids)
    lane_onset, lane_end = np.repeat(onset, n), np.repeat(end, n)
    for name, config in candidates.items():
        e, b = detector_residuals(config, model, res)
        settings = [config.settings_for(m) for m in ids]
        rho_c = np.tile([s.rho_c or math.inf for s in settings], R)
        t_c = np.tile([s.t_c or 0.0 for s in settings], R)
        scores = score_lanes(
            res.t,
            e.reshape(-1, R * n),
            None if b is None else b.reshape(-1, R * n),
            rho_c,
            t_c,
            lane_onset,
            lane_end,
            study.margins,
        )
        # the smallest step the calibrated threshold lets through: e -> (alpha / beta) zeta for the paper's
        # filter (eq (35)), e -> zeta for the momentum observer
        gain = [1.0 if s.detector == "momentum" else s.alpha / s.beta for s in settings]
        steps = [(s.rho_c or math.inf) / g for s, g in zip(settings, gain, strict=True)]
        # for the diagnosis, the same for every run of the batch (the momentum observer's residual is not eq
        # (18)'s filter: the signatures do not hold for it)
        diagnosed = settings[0].detector != "momentum"
        rho = np.array([s.rho_c or math.inf for s in settings])
        monitoring = (res.t - res.t[0])[:, None] > np.array([s.t_c or 0.0 for s in settings])[None, :]
        modules = [(module_model(m), detector_params(s, m)) for s, m in zip(settings, model.modules, strict=True)]
        for r, rec in enumerate(records):
            min_step = {str(m): step for m, step in zip(ids, steps, strict=True)}
            window = windows[r]
            if b is not None and window is not None:
                # eq (31)'s threshold is rho_c + b(t): the smallest step it lets through grows by b's mean over the
                # fault's first second (the window its size is measured over)
                w, jf = window
                min_step[str(ids[jf])] = ((settings[jf].rho_c or math.inf) + float(np.mean(b[w, r, jf]))) / gain[jf]
            mods = {}
            for j, m in enumerate(ids):
                lane = r * n + j
                mods[str(m)] = {
                    "fa": scores.fa[lane].tolist(),
                    "first": _none_if_nan(scores.first[lane]),
                    "after": scores.after[lane].tolist(),
                    "peak": float(scores.peak[lane]),
                    "monitored": float(scores.monitored[lane]),
                }
            rec["detectors"][name] = {"modules": mods, "min_step": min_step}
            if rec["fault"] is not None:
                # a fault before its module's t_c is not watched from its onset: counted apart (metrics.aggregate)
                jf = ids.index(rec["fault"]["module"])
                rec["detectors"][name]["onset_before_t_c"] = bool(onset[r] - res.t[0] <= (settings[jf].t_c or 0.0))
            if rec["fault"] is not None and r not in res.diverged and diagnosed:
                # the agents' diagnosis and the supervisor's attribution, as they would end up live
                limit = rho[None, :] if b is None else rho[None, :] + b[:, r, :]
                rec["detectors"][name]["diagnosis"] = diagnose_run(
                    res.t,
                    e[:, r, :],
                    np.broadcast_to(limit, e[:, r, :].shape),
                    monitoring,
                    res.qd[:, r, :],
                    res.tau_s[:, r, :],
                    res.tau_cmd[:, r, :],
                    res.applied[:, r, :],
                    ids,
                    modules,
                    [rec["fault"], *([rec["second"]] if rec.get("second") else [])],
                )


def _batch_size(spec: RunSpec, robots: dict[str, RobotConfig], rate: float) -> int:
    """How many runs like ``spec`` a worker simulates together: as many as its memory allows, at most MAX_BATCH."""
    per_run = (spec.duration * rate + 1) * len(robots[spec.robot].modules)
    return max(1, min(MAX_BATCH, int(BATCH_ELEMENTS // per_run)))


def _shares(members: Sequence[Any], count: int) -> list[list[Any]]:
    """``members`` in ``count`` consecutive shares of equal size (the last one the rest)."""
    share = math.ceil(len(members) / max(1, count))
    return [list(members[k : k + share]) for k in range(0, len(members), share)]


def _batches(specs: Sequence[RunSpec], robots: dict[str, RobotConfig], rate: float) -> list[list[RunSpec]]:
    """Report runs of one robot and one role, as many together as a worker's memory allows. The instances of a
    robot share batches: the plant is per run, the detectors per instance (:func:`_evaluate`)."""
    groups: dict[tuple[str, str], list[RunSpec]] = {}
    for s in specs:
        groups.setdefault((s.robot, s.role), []).append(s)
    out = []
    for members in groups.values():
        # equal shares rather than a full batch and a small rest: the runs take the same time each
        out += _shares(members, math.ceil(len(members) / _batch_size(members[0], robots, rate)))
    return out


def _unit_groups(
    units: Sequence[str], specs: dict[str, list[RunSpec]], robots: dict[str, RobotConfig], rate: float
) -> list[tuple[str, list[str]]]:
    """The units to calibrate, by robot, in groups whose calibration runs fit one batch."""
    by_robot: dict[str, list[str]] = {}
    for u in units:
        by_robot.setdefault(specs[u][0].robot, []).append(u)
    out = []
    for key, members in by_robot.items():
        first = specs[members[0]]
        per_unit = max(1, _batch_size(first[0], robots, rate) // len(first))
        out += [(key, group) for group in _shares(members, math.ceil(len(members) / per_unit))]
    return out


def _read_records(path: Path) -> list[dict[str, Any]]:
    """The run records written so far; a last line cut short by a stop is dropped (its batch runs again)."""
    if not path.exists():
        return []
    records, good = [], 0
    with path.open("rb") as fh:
        for raw in fh:
            if not raw.endswith(b"\n"):  # cut short, even if what is there parses: the next write would join it
                break
            try:
                records.append(json.loads(raw))
            except json.JSONDecodeError:
                break
            good += len(raw)
    with path.open("r+b") as fh:
        fh.truncate(good)
    return records


def _pool(jobs: int) -> ProcessPoolExecutor:
    # spawned, never forked: the caller may hold threads (and the workers import pinocchio themselves)
    return ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))


def _study_identity(study: StudyConfig) -> dict[str, Any]:
    return study.model_dump(mode="json")


def _filled(held: Any) -> dict[str, Any] | None:
    """A held identity as this version dumps it: fields it did not have yet at their defaults (a folder written
    before a study file grew a field is still that study's); ``None`` if it is no study of this version's."""
    if not isinstance(held, dict):
        return None
    try:
        return StudyConfig.model_validate(held).model_dump(mode="json")
    except ValidationError:
        return None


def _same_study(held: Any, identity: Any) -> bool:
    """Two identities alike, a field the held one lacks at its default."""
    return bool(_filled(held) == identity)


# what a study may grow by and keep what it did: more fault-free hours, more fault runs (each drawn on from its
# own stream, so the runs drawn before stay as they were)
GROWABLE = ("fault_free_hours",)
GROWABLE_PER_ROBOT = ("fault_runs", "two_fault_runs")


def _grown_from(held: Any, identity: dict[str, Any], held_runs: Sequence[Any], specs: Sequence[RunSpec]) -> bool:
    """Whether ``identity`` is the held study grown (:data:`GROWABLE`, at least as large) with every held run among
    its own, unchanged: its calibration, commissioning and records stay good."""
    before = _filled(held)
    if before is None:
        return False

    def shrunk(x: dict[str, Any], like: dict[str, Any]) -> dict[str, Any]:
        out = {k: (like[k] if k in GROWABLE else v) for k, v in x.items() if k != "robots"}
        out["robots"] = {
            key: {k: (like["robots"].get(key, {}).get(k) if k in GROWABLE_PER_ROBOT else v) for k, v in entry.items()}
            for key, entry in x["robots"].items()
        }
        return out

    if shrunk(before, identity) != shrunk(identity, identity) or set(before["robots"]) != set(identity["robots"]):
        return False
    if before["fault_free_hours"] > identity["fault_free_hours"] or any(
        before["robots"][k][f] > identity["robots"][k][f] for k in identity["robots"] for f in GROWABLE_PER_ROBOT
    ):
        return False
    # as draw.json holds them (its JSON: a module's key a string), a field an older folder's runs lack being None
    now = {s.id: _unset_dropped(json.loads(s.model_dump_json())) for s in specs}
    return all(isinstance(r, dict) and now.get(str(r.get("id"))) == _unset_dropped(r) for r in held_runs)


def _unset_dropped(x: Any) -> Any:
    """``x`` without the keys whose value is ``None``, at every depth."""
    if isinstance(x, dict):
        return {k: _unset_dropped(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_unset_dropped(v) for v in x]
    return x


def run_study(
    study: StudyConfig,
    out: Path,
    jobs: int | None = None,
    progress: Progress | None = None,
    fresh: bool = False,
) -> dict[str, Any]:
    """Run (or resume) ``study`` into ``out``; return the figures also written to ``out/results.json``.

    Raises:
        StudyError: ``out`` holds another study's files (give another folder, or ``fresh``).
    """
    say = progress or (lambda _msg: None)
    jobs = max(1, jobs or os.cpu_count() or 1)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    robots = {key: load_robot_config(entry.robot) for key, entry in study.robots.items()}
    for key, entry in study.robots.items():
        if entry.payload is not None:
            missing = [m for m in entry.payload.modules if m not in {x.id for x in robots[key].modules}]
            if missing:
                raise ConfigError(f"study {study.name!r}", [(f"robots.{key}.payload.modules", f"no module {missing}")])
        # the timing truth is refused before anything runs (commissioning would otherwise simulate first)
        timed = [name or "realism" for name, spec in entry.realism_conditions() if spec and "timing" in spec]
        own = robots[key].realism
        if own is not None and own.timing is not None:
            timed.append("its robot file")
        if timed:
            raise StudyError(f"{key} ({', '.join(timed)}): {_TIMING}")
    candidates = candidate_configs(study)
    for key, robot in robots.items():
        for name, cfg in candidates.items():
            try:
                _kind(cfg, robot)
            except StudyError as exc:
                raise StudyError(f"candidate {name!r} on {key}: {exc}") from None
    specs = draw_study(study, robots)
    draw_path, cal_path, runs_path = out / "draw.json", out / "calibration.json", out / "runs.jsonl"
    com_path = out / "commissioning.json"
    identity = _study_identity(study)
    if fresh or not draw_path.exists():
        # without its draw, a folder's calibration and runs cannot be told to be this study's: start over
        for p in (draw_path, cal_path, runs_path, com_path):
            p.unlink(missing_ok=True)
    if draw_path.exists():
        held = json.loads(draw_path.read_text())
        if _same_study(held.get("study"), identity):
            pass
        elif _grown_from(held.get("study"), identity, held.get("runs") or [], specs):
            # more hours or fault runs than the folder's: its runs stay, the new ones are done on top
            say(f"{out} holds this study with fewer runs: it grows by {len(specs) - len(held['runs'])} run(s)")
            _write_json(draw_path, {"study": identity, "runs": [s.model_dump(mode="json") for s in specs]})
        else:
            raise StudyError(
                f"{out} holds another study (other settings or seed): give another --out, or --fresh to start over"
            )
    else:
        _write_json(draw_path, {"study": identity, "runs": [s.model_dump(mode="json") for s in specs]})
    say(
        f"study {study.name!r}, seed {study.seed}: {len(specs)} runs on {len(robots)} robot(s), "
        f"{len(candidates)} detector(s), {jobs} worker process(es); output in {out}"
    )
    commissioned: dict[str, Any] = json.loads(com_path.read_text()) if com_path.exists() else {}
    calibration: dict[str, Any] = json.loads(cal_path.read_text()) if cal_path.exists() else {}
    robot_files = out / "commissioning"

    def model_path(unit: str) -> str | None:
        return str(_robot_file(robot_files, unit)) if unit in commissioned else None

    with _pool(jobs) as pool:
        pairs: dict[str, list[tuple[RunSpec, RunSpec]]] = {}
        by_id = {s.id: s for s in specs}
        for s in specs:
            if s.role == "excitation" and unit_of(s) not in commissioned:
                pairs.setdefault(s.robot, []).append((s, by_id[f"{unit_of(s)}/validation"]))
        if pairs:
            count = sum(map(len, pairs.values()))
            say(f"commissioning {count} robot instance(s): mrr excite's motion, then mrr identify")
        # a robot's instances in tasks of a few: their runs simulated together, and enough tasks to share out
        com_futures = [
            pool.submit(_commission, _CommissioningTask(key, study.robots[key].robot, chunk, study, str(robot_files)))
            for key, members in pairs.items()
            for chunk in _shares(members, math.ceil(len(members) / COMMISSIONING_CHUNK))
        ]
        for fut in _as_done(com_futures):
            for got in fut.result():
                robot_files.mkdir(exist_ok=True)
                _robot_file(robot_files, got["unit"]).write_text(got.pop("text"))
                commissioned[got["unit"]] = got
                _write_json(com_path, commissioned)
                say(f"  {got['unit']}: commissioned in {got['seconds']:.0f} s; {_fmt_identified(got['modules'])}")
        cal_specs: dict[str, list[RunSpec]] = {}
        for s in specs:
            if s.role == "calibration":
                cal_specs.setdefault(unit_of(s), []).append(s)
        todo = [u for u in cal_specs if u not in calibration]
        if todo:
            say(f"calibrating every detector on {study.calibration_runs} fault-free run(s) each: {', '.join(todo)}")
        # a robot's units together, as many runs a task as a batch holds (each unit calibrated on its own runs)
        futures = [
            pool.submit(
                _calibrate,
                _CalibrationTask(
                    key,
                    study.robots[key].robot,
                    [_CalibratedUnit(u, cal_specs[u], model_path(u)) for u in group],
                    study,
                    candidates,
                ),
            )
            for key, group in _unit_groups(todo, cal_specs, robots, study.rate)
        ]
        for fut in _as_done(futures):
            for got in fut.result():
                calibration[got["unit"]] = got
                _write_json(cal_path, calibration)
                say(f"  {got['unit']}: calibrated in {got['seconds']:.0f} s; tau_ref {_fmt_ref(got['tau_ref'])}")
        records = _read_records(runs_path)
        done = {r["id"] for r in records}
        report = [s for s in specs if s.role in REPORT_ROLES and s.id not in done]
        # the costliest first (simulated time x modules), so that no long batch is left alone at the end
        batches = sorted(
            _batches(report, robots, study.rate),
            key=lambda b: -b[0].duration * len(b) * len(robots[b[0].robot].modules),
        )
        total = len([s for s in specs if s.role in REPORT_ROLES])
        resumed = len(done)
        if done:
            say(f"resuming: {len(done)} of {total} report runs already done")
        calibrated = {
            unit: {name: DetectorConfig.model_validate_json(json.dumps(cfg)) for name, cfg in cal["configs"].items()}
            for unit, cal in calibration.items()
        }
        pending: dict[Future[list[dict[str, Any]]], list[RunSpec]] = {}
        for batch in batches:
            key = batch[0].robot
            units = {
                unit: _UnitDetectors(
                    calibrated[unit], {int(m): v for m, v in calibration[unit]["tau_ref"].items()}, model_path(unit)
                )
                for unit in {unit_of(s) for s in batch}
            }
            pending[pool.submit(_evaluate, _BatchTask(key, study.robots[key].robot, batch, study, units))] = batch
        t_run = time.perf_counter()
        done_now = 0
        with runs_path.open("a") as fh:
            for fut in _as_done(pending):
                batch_records = fut.result()
                for rec in batch_records:
                    fh.write(json.dumps(rec) + "\n")
                fh.flush()
                records += batch_records
                done_now += len(batch_records)
                elapsed = time.perf_counter() - t_run
                left = total - len(records)
                eta = elapsed / done_now * left if done_now else math.nan
                say(
                    f"  {len(records)}/{total} runs ({batch_records[0]['robot']} {batch_records[0]['role']} "
                    f"x{len(batch_records)}), {elapsed:.0f} s, about {eta:.0f} s left"
                )
    ids = {key: [m.id for m in robot.modules] for key, robot in robots.items()}
    # the roles again from the alarms the records hold: the supervisor's rule as this version has it, even for runs
    # done before it changed
    attribute_records(records, ids)
    kinds = {name: _kind(cfg, next(iter(robots.values()))) for name, cfg in candidates.items()}
    figures = aggregate(records, study.margins, ids)
    matched = matched_rates(records, study.margins, MATCHED_RATES)
    per_module = [name for name in candidates if kinds[name] in PER_MODULE]
    diverged = [r["id"] for r in records if r.get("diverged")]
    results = {
        "study": identity,
        "seed": study.seed,
        "runs": {
            "calibration": sum(1 for s in specs if s.role == "calibration"),
            "fault_free": sum(1 for s in specs if s.role == "fault_free"),
            "fault": sum(1 for s in specs if s.role == "fault"),
            "two_faults": sum(1 for s in specs if s.role == "two_faults"),
            "commissioning": sum(1 for s in specs if s.role in ("excitation", "validation")),
            "diverged": diverged,
        },
        "simulated_seconds": sum(s.duration for s in specs),
        "commissioning": commissioned,
        "calibration": calibration,
        "figures": figures,
        "matched": matched,
        "diagnosis": aggregate_diagnosis(records),
        "attribution": aggregate_attribution(records),
        "recommended": recommend(figures, list(candidates), kinds),
        # issue 21's rule (experiments.shipping): bounds on false alarms pooled and per condition, no miss above
        # the smallest step, the diagnosis targets
        "shipping": ship_decision(records, study.margins, ids, per_module, matched),
        "wall_seconds": time.perf_counter() - started,
        "jobs": jobs,
        # a resumed study did part of its work in an earlier session: say how much, and the workers' time in all
        "resumed_runs": resumed,
        "worker_seconds": sum(c.get("seconds", 0.0) for c in calibration.values())
        + sum(c.get("seconds", 0.0) for c in commissioned.values())
        + sum(r.get("seconds", 0.0) for r in records),
    }
    _write_json(out / "results.json", results)
    _write_detector_files(out / "calibration", study, calibration, figures)
    return results


def recommend(figures: dict[str, Any], names: Sequence[str], kinds: dict[str, str]) -> dict[str, Any]:
    """Per robot, the per-module detector (one an agent can run) that did best on its held-out runs.

    Best: no false alarm in the fault-free hours, then the fewest missed faults above the smallest
    detectable step, then the highest detection rate, then the lowest p95 delay. ``meets_target``: no false
    alarm and no such missed fault.
    """
    out: dict[str, Any] = {}
    for robot, by in figures.items():
        scored = []
        for name in names:
            p = by.get(name)
            if kinds[name] not in PER_MODULE or p is None:
                continue
            missed = p["above_min_step"]["missed"]
            scored.append(
                (p["false_alarms"] > 0, missed, -(p["detection_rate"] or 0.0), p["delay_p95"] or math.inf, name)
            )
        if scored:
            scored.sort()
            best = scored[0]
            out[robot] = {
                "name": best[4],
                "ranking": [s[4] for s in scored],
                "meets_target": not best[0] and not best[1],
            }
    return out


def _write_detector_files(
    folder: Path, study: StudyConfig, calibration: dict[str, Any], figures: dict[str, Any]
) -> None:
    """Each calibrated candidate as a detector file (``<robot>.<candidate>.yaml``, or ``<robot>.<k>.<candidate>.yaml``
    for instance ``k``, for ``mrr detect --detector`` and the agents), its calibration record holding how it did on
    the report's runs, which it never saw (pooled over the robot's instances: their figures are the robot's)."""
    folder.mkdir(exist_ok=True)
    for unit, cal in calibration.items():
        key = cal.get("robot", unit)
        runs = cal.get("runs") or [f"{key}/calibration/*"]
        shown = ", ".join(runs) if len(runs) <= 4 else f"{runs[0]}, ... {runs[-1]}"
        for name, raw in cal["configs"].items():
            cfg = DetectorConfig.model_validate_json(json.dumps(raw))
            fig = figures.get(key, {}).get(name)
            lines = [
                f"Candidate {name!r} of study {study.name!r} (seed {study.seed}): "
                f"{study.candidates[name].description or 'see the study file'}.",
                f"Calibrated by `mrr evaluate` on {len(runs)} fault-free runs of {study.calibration_duration:g} s of "
                f"{unit} (draw.json: {shown}), their own motions, payloads, model errors and noise.",
            ]
            if cal.get("model"):
                lines.append(f"Its robot file: {Path(cal['model']).name}, identified from {unit}'s own excitation.")
            if fig is not None and cfg.calibration is not None:
                held = {
                    int(m): HoldoutRecord(
                        runs=int(v["runs"]),
                        false_alarms=int(v["false_alarms"]),
                        margin_used=float(v["peak_margin_used"]),
                    )
                    for m, v in fig["modules"].items()
                }
                sources = [f"{key}/fault_free/*", f"{key}/fault/* (before the onset)"]
                record = cfg.calibration.model_copy(update={"holdout_sources": sources, "holdout": held})
                cfg = cfg.model_copy(update={"calibration": record})
                above = fig["above_min_step"]
                lines += [
                    f"Held out, on {fig['fault_free_runs']} fault-free and {fig['fault_runs']} fault runs it did not "
                    f"see ({fig['monitored_hours']:.2f} h monitored):",
                    f"  false alarms: {fig['false_alarms']} ({fig['false_alarms_per_hour']:.2f} per hour); largest "
                    f"(|e| - b) / rho_c before any fault: {fig['peak_margin_used']:.3g}",
                    f"  faults detected: {_share(fig['detection_rate'])} of {fig['fault_runs']}; missed above the "
                    f"smallest detectable step: {above['missed']} of {above['runs']}; delay p50 / p95: "
                    f"{_secs(fig['delay_p50'])} / {_secs(fig['delay_p95'])}",
                    f"  another module flagged too: {_share(fig['neighbour_flag_rate'])} of the fault runs",
                ]
            text = dump_detector_config(cfg, "\n".join(lines))
            (folder / f"{unit.replace('#', '.')}.{name}.yaml").write_text(text)


def _share(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f} %"


def _secs(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g} s"


def _as_done(futures: Iterable[Future[Any]]) -> Iterable[Future[Any]]:
    left = set(futures)
    while left:
        finished, left = wait(left, return_when=FIRST_COMPLETED)
        yield from finished


def _fmt_identified(modules: dict[str, Any]) -> str:
    """The largest error of each parameter over the modules, relative to the drawn truth (refused ones left out)."""
    names = ("rotor_inertia", "B", "Fc", "Fs", "Ftau")
    told = [{n: c for n, c in p.items() if c["truth"] and not c["refused"]} for p in modules.values()]
    worst = {n: max((abs(p[n]["value"] / p[n]["truth"] - 1.0) for p in told if n in p), default=None) for n in names}
    shown = ", ".join(f"{n} {'refused' if v is None else f'{100 * v:.1f} %'}" for n, v in worst.items())
    return f"largest error off the drawn truth: {shown}"


def _fmt_ref(tau_ref: dict[str, float]) -> str:
    return ", ".join(f"{m}: {v:.3g}" for m, v in tau_ref.items()) + " Nm"


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)
