"""The diagnosis measured on the study's fault runs: kind, onset, size, and primary or consequential.

For each fault run and detector, :func:`diagnose_run` does what the agents and the supervisor do live.
Every module whose flag rises at or after the fault's onset is latched at its first flag. Its diagnosis
(:func:`module_agent.core.diagnose`) uses the samples an agent has: the last 8192 before the flag and
10 s after it. Its longest flag episode is what the agent would report, and the supervisor's rule
(:func:`supervisor.attribution.attribute`) runs over those alarms with the chain as topology. The
result is the final state of the live view, once every agent has looked again.

Against the truth the simulator knows, for the faulty module:

- ``onset_error``: the estimated onset minus the *effective* onset, the first sample at or after the
  fault's onset where the actuator delivered other than commanded (a saturation bites only once
  ``|tau_cmd|`` passes its level) [s];
- ``size_error``: the RMS of the fitted ``zeta(t)`` minus the true ``tau_a - tau_cmd``, over the fit's
  samples from the effective onset, relative to the true RMS. This one measure serves every kind,
  a wrong one too.

:func:`aggregate_diagnosis` turns the records into the figures of docs/evaluation.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from module_agent.core import DetectorParams, ModuleModel, diagnose_flag, longest_flag_episode
from module_agent.monitor import END_WATCH, FIRST_FIT_SPAN, FLAG_GAP, RING
from mrr_contract.kinds import DIAGNOSED_KINDS, FAULT_KINDS
from supervisor.attribution import AttributionRule, attribute

from .intervals import clopper_pearson
from .metrics import percentile

__all__ = [
    "STEP_LIKE",
    "aggregate_attribution",
    "aggregate_diagnosis",
    "attribute_records",
    "attribute_run",
    "diagnose_run",
    "flag_episodes",
]

F64 = NDArray[np.float64]

# the agent's own (module_agent.monitor): the samples kept before a flag, how long after it, its first fit's span;
# the fit's longest span after the flag (module_agent.core.diagnose)
FIRST_FIT = FIRST_FIT_SPAN
FIT_SPAN = 1.0
# the supervisor's rule, as it ships; and as it was before issue 21 (an onset before the other's alone made a
# credible alarm primary), scored on the same alarms
RULE = AttributionRule()
RULE_BEFORE = AttributionRule(own_onset=False)
# faults whose zeta steps at the onset: the onset bound (20 ms at p95) is for these
STEP_LIKE = ("bias", "free_swing", "gain_loss")


def flag_episodes(t: F64, flags: NDArray[np.bool_], gap: float = FLAG_GAP) -> float:
    """The longest episode of ``flags`` (flagged samples less than ``gap`` apart), first to last [s]."""
    return longest_flag_episode(t, flags, gap)


def diagnose_run(
    t: F64,
    e: F64,
    limit: F64,
    monitoring: NDArray[np.bool_],
    qd: F64,
    tau_s: F64,
    tau_cmd: F64,
    applied: F64,
    ids: Sequence[int],
    modules: Sequence[tuple[ModuleModel, DetectorParams]],
    faults: Sequence[dict[str, Any]],
) -> dict[str, Any]:
    """One fault run (one fault, or two on two modules) under one detector.

    Args:
        t: sample times ``(T,)`` [s]; e, limit, qd, tau_s, tau_cmd, applied: ``(T, n)`` per module: the
            residual, the threshold it is compared with (rho_c, plus eq (30)'s bound) [Nm], the measured
            velocity [rad/s] and torque, the command and what the actuator delivered [Nm]; monitoring:
            ``(T, n)`` after ``t_c``.
        ids: the module ids, base first (the chain); modules: each one's model and detector parameters.
        faults: the run's faults (``module``, ``kind``, ``onset``, ``end``), the first first.
    """
    onset = min(float(f["onset"]) for f in faults)
    faulty = {int(f["module"]): f for f in faults}
    flags = monitoring & (np.abs(e) > limit)
    out: dict[str, Any] = {}
    for j, mid in enumerate(ids):
        if flags[t < onset, j].any():
            out[str(mid)] = {"latched_before": True}  # a false alarm already latched it: not attributed
            continue
        hits = np.flatnonzero(flags[:, j] & (t >= onset))
        if hits.size == 0:
            continue
        k = int(hits[0])
        t_d = float(t[k])
        keep = (np.arange(t.size) > k - RING) & (t <= t_d + END_WATCH)
        longest = flag_episodes(t[keep], flags[keep, j])
        model, params = modules[j]
        entry: dict[str, Any] = {"detected": t_d, "longest_flag": longest}
        try:
            d = diagnose_flag(
                t[keep],
                e[keep, j],
                qd[keep, j],
                tau_s[keep, j],
                tau_cmd[keep, j],
                model,
                params,
                t_d,
                fit_span=FIT_SPAN,
            )
        except ValueError as exc:
            entry["error"] = str(exc)
            out[str(mid)] = entry
            continue
        entry.update(
            kind=d.kind,
            onset=d.onset,
            zeta=d.zeta,
            parameter=d.parameter,
            explained=d.explained,
            ended=d.ended,
            end=d.end,
            # none: not bounded from below by the samples (JSON has no -inf)
            onset_earliest=d.onset_earliest if math.isfinite(d.onset_earliest) else None,
            onset_latest=d.onset_latest,
        )
        if mid in faulty:
            entry.update(_against_truth(t, tau_cmd[:, j], applied[:, j], d, faulty[mid], t_d))
        out[str(mid)] = entry
    attribute_run(out, ids)
    return out


class _Diagnosed:
    """A diagnosis as a run's record holds it, with the attributes :meth:`AttributionRule.alarm` reads."""

    def __init__(self, entry: dict[str, Any]) -> None:
        self.kind = entry["kind"]
        self.onset = entry["onset"]
        self.explained = entry["explained"]
        self.ended = entry["ended"]
        self.end = entry.get("end")
        self.onset_earliest = entry.get("onset_earliest")
        self.onset_latest = entry.get("onset_latest")


def attribute_run(diagnosis: dict[str, Any], ids: Sequence[int]) -> None:
    """The supervisor's roles of one run's alarms (its :func:`diagnose_run` entries), in place: ``consequential_of``
    under the rule as it ships, ``consequential_of_before`` under the rule before issue 21; ``ids`` is the chain.
    Roles are derived from what the record holds, so a changed rule re-scores a study's runs without simulating
    them again (:func:`attribute_records`)."""
    alarms = []
    for mid in ids:
        entry = diagnosis.get(str(mid))
        if entry is None or "detected" not in entry:
            continue
        d = _Diagnosed(entry) if "kind" in entry else None
        alarms.append(RULE.alarm(mid, entry["detected"], d, entry.get("longest_flag", 0.0)))
    for key, rule in (("consequential_of", RULE), ("consequential_of_before", RULE_BEFORE)):
        for mid, of in attribute(alarms, rule, list(ids)).items():
            diagnosis[str(mid)][key] = of


def attribute_records(records: Sequence[dict[str, Any]], chains: Mapping[str, Sequence[int]]) -> None:
    """:func:`attribute_run` over every fault run's diagnoses, in place (``chains``: each robot's modules, base
    first)."""
    for rec in records:
        for det in rec.get("detectors", {}).values():
            if det.get("diagnosis") is not None:
                attribute_run(det["diagnosis"], chains[rec["robot"]])


def _against_truth(t: F64, tau_cmd: F64, applied: F64, d: Any, fault: dict[str, Any], t_d: float) -> dict[str, Any]:
    zeta = applied - tau_cmd
    delivered_otherwise = (t >= fault["onset"]) & (np.abs(zeta) > 1e-6)
    if not delivered_otherwise.any():
        return {"effective_onset": None}
    t0 = float(t[np.argmax(delivered_otherwise)])
    stop = min(t_d + FIT_SPAN, float(fault["end"])) if fault.get("end") is not None else t_d + FIT_SPAN
    span = (t >= t0) & (t <= stop)
    out: dict[str, Any] = {
        "effective_onset": t0,
        "onset_error": d.onset - t0,
        # the interval against the fault's own onset (a clip or a gain loss may bite only later: the data cannot
        # tell when it began, the interval must say so)
        "onset_covered": bool(d.onset_earliest <= fault["onset"] <= d.onset_latest),
        # none: unbounded below
        "onset_width": d.onset_latest - d.onset_earliest if math.isfinite(d.onset_earliest) else None,
    }
    if t_d < fault["onset"]:
        # latched before its own fault began (a jolt of the other's, in a two-fault run): not this fault's diagnosis
        out["onset_covered"] = None
    truth = zeta[span]
    rms = float(np.sqrt(np.mean(truth**2))) if truth.size else 0.0
    fitted = d.profile(t[span], tau_cmd[span])
    if rms > 0.0 and np.all(np.isfinite(fitted)):
        out["size_error"] = float(np.sqrt(np.mean((fitted - truth) ** 2))) / rms
    return out


def aggregate_diagnosis(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per robot and detector: kind confusion, onset and size errors, primary and consequential counts (single-fault
    runs), and how often the onset intervals held the fault's onset (every fault of the fault runs, two-fault runs'
    included).

    A faulty module counts as *above the minimum step* when the fault's effect over its first second is at
    least the smallest step the detector's threshold lets through (the detection figures' criterion).
    """
    out: dict[str, Any] = {}
    for rec in records:
        fault = rec.get("fault")
        if rec.get("diverged") or fault is None or rec.get("effect") is None or rec["effect"] <= 1e-6:
            continue
        if rec.get("second") is not None:
            # a two-fault run: its attribution is aggregate_attribution's; the onset intervals of both its faults count
            for name, det in rec["detectors"].items():
                for f in (fault, rec["second"]):
                    mine = (det.get("diagnosis") or {}).get(str(f["module"])) or {}
                    if mine.get("onset_covered") is not None:
                        _count_interval(out.setdefault(rec["robot"], {}).setdefault(name, _empty()), f["kind"], mine)
            continue
        own = str(fault["module"])
        truth = fault["kind"]
        ended = fault.get("end") is not None
        payload = bool(rec.get("payload_events"))
        for name, det in rec["detectors"].items():
            diag = det.get("diagnosis")
            if diag is None:
                continue
            a = out.setdefault(rec["robot"], {}).setdefault(name, _empty())
            step = det["min_step"][own]
            above = step > 0 and rec["effect"] / step >= 1.0
            mine = diag.get(own)
            if mine is not None and "detected" in mine:
                kind = mine.get("kind", "none")
                a["confusion"].setdefault(truth, {}).setdefault(kind, 0)
                a["confusion"][truth][kind] += 1
                if above:
                    a["above"]["runs"] += 1
                    a["above"]["right"] += int(kind == truth)
                a["diagnosed"] += 1
                a["right"] += int(kind == truth)
                if mine.get("onset_error") is not None:
                    a["onset_errors"].setdefault(truth, []).append((abs(mine["onset_error"]), above))
                if mine.get("onset_covered") is not None:  # none: latched before its fault began
                    _count_interval(a, truth, mine)
                if mine.get("size_error") is not None:
                    a["size_errors"].setdefault(truth, []).append((mine["size_error"], above))
                role = "primary" if mine.get("consequential_of") is None else "consequential"
                for group in ("all", *(["ended"] if ended else []), *(["payload"] if payload else [])):
                    a["faulty"][group][role] += 1
            for mid, m in diag.items():
                if mid == own or "detected" not in m:
                    continue
                role = "primary" if m.get("consequential_of") is None else "consequential"
                after_end = ended and m["detected"] >= fault["end"]
                for group in ("all", *(["ended"] if after_end else []), *(["payload"] if payload else [])):
                    a["neighbours"][group][role] += 1
    return {robot: {name: _summary(a) for name, a in by.items()} for robot, by in out.items()}


def _count_interval(a: dict[str, Any], kind: str, mine: dict[str, Any]) -> None:
    """Count a faulty module's onset interval (whether it held the onset, how wide) under its fault's ``kind``."""
    a["onset_intervals"].setdefault(kind, []).append((mine["onset_covered"], mine["onset_width"]))


def _empty() -> dict[str, Any]:
    roles = {"primary": 0, "consequential": 0}
    return {
        "confusion": {},
        "diagnosed": 0,
        "right": 0,
        "above": {"runs": 0, "right": 0},
        "onset_errors": {},
        "onset_intervals": {},
        "size_errors": {},
        "faulty": {g: dict(roles) for g in ("all", "ended", "payload")},
        "neighbours": {g: dict(roles) for g in ("all", "ended", "payload")},
    }


def _summary(a: dict[str, Any]) -> dict[str, Any]:
    def spread(pairs: list[tuple[float, bool]], above_only: bool = False) -> dict[str, Any]:
        values = [v for v, above in pairs if above or not above_only]
        return {"n": len(values), "p50": percentile(values, 50), "p95": percentile(values, 95)}

    onset = a["onset_errors"]
    size = a["size_errors"]
    step_like = [v for k in STEP_LIKE for v in onset.get(k, [])]
    sizes = [v for vs in size.values() for v in vs]
    return {
        "diagnosed": a["diagnosed"],
        "kind_accuracy": a["right"] / a["diagnosed"] if a["diagnosed"] else None,
        "kind_accuracy_above_min_step": a["above"]["right"] / a["above"]["runs"] if a["above"]["runs"] else None,
        "above_min_step": a["above"]["runs"],
        "confusion": {k: a["confusion"][k] for k in FAULT_KINDS if k in a["confusion"]},
        "diagnosed_kinds": [*DIAGNOSED_KINDS, "none"],
        "onset_error_step_like": spread(step_like),
        "onset_error_step_like_above_min_step": spread(step_like, above_only=True),
        "onset_error": {k: spread(onset[k]) for k in FAULT_KINDS if k in onset},
        "onset_interval": {k: _coverage(a["onset_intervals"][k]) for k in FAULT_KINDS if k in a["onset_intervals"]},
        "size_error": spread(sizes),
        "size_error_above_min_step": spread(sizes, above_only=True),
        "size_error_by_kind": {k: spread(size[k]) for k in FAULT_KINDS if k in size},
        "faulty": a["faulty"],
        "neighbours": a["neighbours"],
    }


def _coverage(pairs: list[tuple[bool, float | None]]) -> dict[str, Any]:
    """How often the onset intervals held the fault's onset, with a 95 % interval, and how wide they were [s] (those
    bounded below; ``unbounded``: how many were not)."""
    covered = sum(c for c, _ in pairs)
    widths = [w for _, w in pairs if w is not None]
    lo, hi = clopper_pearson(covered, len(pairs))
    return {
        "n": len(pairs),
        "covered": covered,
        "coverage": covered / len(pairs) if pairs else None,
        "coverage_interval": [lo, hi],
        "unbounded": len(pairs) - len(widths),
        "width_p50": percentile(widths, 50),
        "width_p95": percentile(widths, 95),
    }


def aggregate_attribution(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per robot and detector, the supervisor's attribution against the truth, on single-fault and on two-fault runs
    apart: how often a truly faulty module that flagged is reported primary (*primary recall*), and how often a
    module reported consequential is truly not faulty (*consequential precision*). A module latched by a false
    alarm before the onset is not attributed and not counted. The rule as it ships under ``single`` and
    ``two_faults``; the rule before issue 21 (:data:`RULE_BEFORE`) on the same alarms under ``single_before`` and
    ``two_faults_before``.
    """
    out: dict[str, Any] = {}
    for rec in records:
        fault = rec.get("fault")
        if rec.get("diverged") or fault is None:
            continue
        faulty = {str(fault["module"])} | ({str(rec["second"]["module"])} if rec.get("second") else set())
        group = "two_faults" if rec.get("second") else "single"
        for name, det in rec["detectors"].items():
            diag = det.get("diagnosis")
            if diag is None:
                continue
            by = out.setdefault(rec["robot"], {}).setdefault(name, {})
            for suffix, key in (("", "consequential_of"), ("_before", "consequential_of_before")):
                a = by.setdefault(group + suffix, {"runs": 0, "faulty_flagged": 0, "faulty_primary": 0,
                                                   "consequential": 0, "consequential_right": 0,
                                                   "runs_all_right": 0})  # fmt: skip
                a["runs"] += 1
                right = True
                for mid, m in diag.items():
                    if "detected" not in m:
                        continue
                    consequential = m.get(key) is not None
                    if consequential:
                        a["consequential"] += 1
                        a["consequential_right"] += int(mid not in faulty)
                    if mid in faulty:
                        a["faulty_flagged"] += 1
                        a["faulty_primary"] += int(not consequential)
                    # right: a faulty module primary, a healthy one consequential
                    right &= (mid in faulty) != consequential
                a["runs_all_right"] += int(right)
    for by_name in out.values():
        for by in by_name.values():
            for a in by.values():
                a["primary_recall"] = a["faulty_primary"] / a["faulty_flagged"] if a["faulty_flagged"] else None
                a["consequential_precision"] = (
                    a["consequential_right"] / a["consequential"] if a["consequential"] else None
                )
    return out
