"""Scores of the study: per module and threshold factor, then per robot and detector.

A *lane* is one module's detector over one run. :func:`score_lanes` reads its residual against its
threshold scaled by each factor ``m`` of the study's grid (``|e| > m rho_c + b`` after ``t_c``; at
``m = 1`` exactly the detector's own flag, eq (53) or (31)) and counts, per lane and factor:

- ``fa``: alarms raised before the fault's onset, over the whole run if it has none: a flag rising more
  than :data:`REARM` after the lane's last flagged sample (one that comes back sooner, as a residual
  hovering at its threshold does, continues the same alarm);
- ``first``: the first flag raised in the fault's window ``[onset, end + grace)`` (the run's end for a
  lasting fault), or none; on the faulty module a detection, on another one a neighbour's flag;
- ``after``: flags raised after the window of a fault that ended (what its end sets off).

:func:`aggregate` turns the lanes of many runs into the figures a user weighs: false alarms per hour,
detection and missed-detection rates, delays per fault kind and size, the isolation (confusion)
matrix, the ROC over the factors, and detection against the size a step must have to be seen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["GRACE", "LaneScores", "REARM", "aggregate", "percentile", "score_lanes"]

F64 = NDArray[np.float64]

# after a fault ends, its filtered residual needs a few filter time constants (1/beta = 0.1 s) to fade: a
# flag raised this long after the end still counts as the fault's detection
GRACE = 0.5
# flags within this long of the last flagged sample are one alarm [s]: an operator sees one event, and the agent
# latches the first flag anyway
REARM = 1.0


@dataclass(frozen=True)
class LaneScores:
    """What :func:`score_lanes` found, per lane ``(L,)`` or per lane and factor ``(L, G)``."""

    fa: NDArray[np.int64]
    first: F64  # NaN: no flag in the window
    after: NDArray[np.int64]
    peak: F64  # largest (|e| - b) / rho_c while monitored before the onset
    monitored: F64  # [s] monitored (after t_c) before the onset


def score_lanes(
    t: F64,
    e: F64,
    bound: F64 | None,
    rho_c: F64,
    t_c: F64,
    onset: F64,
    end: F64,
    margins: Sequence[float],
) -> LaneScores:
    """Score ``L`` lanes sampled at the same times.

    Args:
        t: sample times ``(T,)`` [s], from the run's start.
        e: residuals ``(T, L)`` [Nm]; bound: eq (30)'s computed part of each threshold ``(T, L)``, or none.
        rho_c, t_c: each lane's calibrated threshold [Nm] and convergence time [s], ``(L,)``.
        onset: each lane's fault onset [s] (``inf`` for none), ``(L,)``; end: the window's end [s] (the
            fault's end plus :data:`GRACE`, ``inf`` for a lasting fault), ``(L,)``.
        margins: the factors on ``rho_c``, increasing.
    """
    T, L = e.shape
    abs_e = np.abs(e)
    cover = abs_e if bound is None else abs_e - bound
    monitoring = (t - t[0])[:, None] > t_c[None, :]
    before = t[:, None] < onset[None, :]
    in_window = ~before & (t[:, None] < end[None, :])
    after_window = t[:, None] >= end[None, :]
    G = len(margins)
    fa = np.zeros((L, G), dtype=np.int64)
    after = np.zeros((L, G), dtype=np.int64)  # flags raised (rising edges) after the window
    first = np.full((L, G), np.nan)
    for g, m in enumerate(margins):
        limit = m * rho_c if bound is None else m * rho_c + bound
        flags = monitoring & (abs_e > limit)
        rising = flags & ~np.vstack([np.zeros((1, L), dtype=bool), flags[:-1]])
        fa[:, g] = _alarms_before(t, flags, rising, before)
        after[:, g] = np.count_nonzero(rising & after_window, axis=0)
        hit = rising & in_window
        found = hit.any(axis=0)
        first[found, g] = t[np.argmax(hit[:, found], axis=0)]
    watched = monitoring & before
    peak = np.where(watched, cover / rho_c[None, :], -np.inf).max(axis=0, initial=-np.inf)
    dt = float(t[1] - t[0]) if T > 1 else 0.0
    monitored = np.count_nonzero(watched, axis=0) * dt
    return LaneScores(fa=fa, first=first, after=after, peak=np.maximum(peak, 0.0), monitored=monitored)


def _alarms_before(
    t: F64, flags: NDArray[np.bool_], rising: NDArray[np.bool_], before: NDArray[np.bool_]
) -> NDArray[np.int64]:
    """Per lane, the alarms raised before its onset: rising edges more than :data:`REARM` after the lane's
    last flagged sample. Edges alternate, rise, fall, rise, ...: the sample before a rise's preceding fall is
    the last one flagged."""
    T, L = flags.shape
    falling = ~flags & np.vstack([np.zeros((1, L), dtype=bool), flags[:-1]])
    # edges lane by lane, in time order within each lane (row-major over the transposed arrays)
    r_lane, r_k = np.divmod(np.flatnonzero(rising.T), T)
    f_lane, f_k = np.divmod(np.flatnonzero(falling.T), T)
    r_start = np.searchsorted(r_lane, np.arange(L))
    f_start = np.searchsorted(f_lane, np.arange(L))
    ordinal = np.arange(r_lane.size) - r_start[r_lane]
    alarm = ordinal == 0
    later = ~alarm
    prev_fall = f_k[f_start[r_lane[later]] + ordinal[later] - 1]
    alarm[later] = t[r_k[later]] - t[prev_fall - 1] > REARM
    counted = alarm & before[r_k, r_lane]
    return np.bincount(r_lane[counted], minlength=L).astype(np.int64)


def percentile(values: Sequence[float], q: float) -> float | None:
    """The ``q``-th percentile (linear), or none of no values."""
    return float(np.percentile(np.asarray(values, dtype=np.float64), q)) if len(values) else None


@dataclass
class _Tally:
    """One detector on one robot, accumulated over runs."""

    margins: int
    fa: NDArray[np.int64] = field(init=False)
    hours: float = 0.0
    fault_free_runs: int = 0
    fault_free_alarmed: int = 0
    peak: float = 0.0
    detected: NDArray[np.int64] = field(init=False)
    effective: int = 0
    delays: dict[tuple[str, float], list[float | None]] = field(default_factory=dict)
    confusion: dict[int, dict[str, int]] = field(default_factory=dict)
    neighbour: int = 0
    after_end: int = 0
    ended: int = 0
    sized: list[tuple[float, bool, str]] = field(default_factory=list)
    ineffective: int = 0
    before_t_c: int = 0  # fault runs whose onset came before the faulty module's t_c (not watched from the onset)
    # per module: (runs, false alarms at the calibrated threshold, largest (|e| - b) / rho_c before any fault)
    modules: dict[str, list[float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.fa = np.zeros(self.margins, dtype=np.int64)
        self.detected = np.zeros(self.margins, dtype=np.int64)


def aggregate(records: Sequence[dict[str, Any]], margins: Sequence[float], ids: dict[str, list[int]]) -> dict[str, Any]:
    """Per robot and detector, the study's figures from its run records (as :mod:`experiments.study` writes them).

    A fault run counts for detection only if its fault changed what the actuator delivered (``effect``
    above 1e-6 Nm: a saturation above every command never bites) and came after the faulty module's ``t_c`` (the
    detector watches it from its onset); the others are counted apart. Two-fault runs are left out (their second
    fault's flags are no neighbour's).
    """
    unit = margins.index(1.0)
    tallies: dict[str, dict[str, _Tally]] = {}
    for rec in records:
        if rec.get("diverged") or rec.get("second") is not None:
            continue  # a two-fault run counts for the attribution alone (diagnosis.aggregate_attribution)
        robot = rec["robot"]
        fault = rec.get("fault")
        for name, det in rec["detectors"].items():
            tally = tallies.setdefault(robot, {}).setdefault(name, _Tally(len(margins)))
            mods = det["modules"]
            fa = np.sum([np.asarray(m["fa"]) for m in mods.values()], axis=0)
            tally.fa += fa
            # the robot's monitored hours: the span every module was watched
            tally.hours += min(m["monitored"] for m in mods.values()) / 3600.0
            tally.peak = max(tally.peak, *(m["peak"] for m in mods.values()))
            for mid, m in mods.items():
                held = tally.modules.setdefault(mid, [0, 0, 0.0])
                held[0] += 1
                held[1] += m["fa"][unit]
                held[2] = max(held[2], m["peak"])
            if fault is None:
                tally.fault_free_runs += 1
                tally.fault_free_alarmed += int(fa[unit] > 0)
                continue
            if rec["effect"] is None or rec["effect"] <= 1e-6:
                tally.ineffective += 1
                continue
            if det.get("onset_before_t_c"):
                tally.before_t_c += 1
                continue
            tally.effective += 1
            own = str(fault["module"])
            firsts = {mid: m["first"] for mid, m in mods.items()}
            seen = [g for g in range(len(margins)) if firsts[own][g] is not None]
            tally.detected[seen] += 1
            t_first = firsts[own][unit]
            delay = None if t_first is None else t_first - fault["onset"]
            tally.delays.setdefault((fault["kind"], abs(fault["size"])), []).append(delay)
            row = tally.confusion.setdefault(int(own), {})
            flagged = [mid for mid in mods if firsts[mid][unit] is not None]
            for mid in flagged:
                row[mid] = row.get(mid, 0) + 1
            if not flagged:
                row["none"] = row.get("none", 0) + 1
            row["runs"] = row.get("runs", 0) + 1
            tally.neighbour += int(any(mid != own for mid in flagged))
            if fault.get("end") is not None:
                tally.ended += 1
                tally.after_end += int(any(m["after"][unit] > 0 for m in mods.values()))
            step = det["min_step"][own]
            tally.sized.append((rec["effect"] / step if step > 0 else math.inf, delay is not None, fault["kind"]))
    out: dict[str, Any] = {}
    for robot, by_name in tallies.items():
        out[robot] = {name: _summary(t, margins, unit, ids[robot]) for name, t in by_name.items()}
    return out


def _summary(t: _Tally, margins: Sequence[float], unit: int, ids: list[int]) -> dict[str, Any]:
    hours = max(t.hours, 1e-12)
    delays = [d for ds in t.delays.values() for d in ds if d is not None]
    above = [(r, hit) for r, hit, _ in t.sized if r >= 1.0]
    below = [(r, hit) for r, hit, _ in t.sized if r < 1.0]
    by_size = []
    for (kind, size), ds in sorted(t.delays.items()):
        got = [d for d in ds if d is not None]
        by_size.append(
            {
                "kind": kind,
                "size": size,
                "runs": len(ds),
                "missed": len(ds) - len(got),
                "delay_p50": percentile(got, 50),
                "delay_p95": percentile(got, 95),
                "delay_max": max(got) if got else None,
            }
        )
    detected_ratios = [r for r, hit, _ in t.sized if hit]
    return {
        "monitored_hours": t.hours,
        "false_alarms": int(t.fa[unit]),
        "false_alarms_per_hour": float(t.fa[unit]) / hours,
        "fault_free_runs": t.fault_free_runs,
        "fault_free_runs_alarmed": t.fault_free_alarmed,
        "peak_margin_used": t.peak,
        "modules": {
            mid: {"runs": int(r[0]), "false_alarms": int(r[1]), "peak_margin_used": r[2]}
            for mid, r in sorted(t.modules.items(), key=lambda kv: int(kv[0]))
        },
        "fault_runs": t.effective,
        "fault_runs_without_effect": t.ineffective,
        "fault_runs_onset_before_t_c": t.before_t_c,
        "detection_rate": t.detected[unit] / t.effective if t.effective else None,
        "missed": int(t.effective - t.detected[unit]),
        "delay_p50": percentile(delays, 50),
        "delay_p95": percentile(delays, 95),
        "delay_max": max(delays) if delays else None,
        "by_kind_and_size": by_size,
        "neighbour_flag_rate": t.neighbour / t.effective if t.effective else None,
        "after_end_flag_rate": t.after_end / t.ended if t.ended else None,
        "confusion": {str(m): {str(k): v for k, v in t.confusion.get(m, {}).items()} for m in ids if m in t.confusion},
        "above_min_step": {"runs": len(above), "missed": sum(1 for _, hit in above if not hit)},
        "below_min_step": {"runs": len(below), "detected": sum(1 for _, hit in below if hit)},
        "smallest_detected_ratio": min(detected_ratios) if detected_ratios else None,
        "sized": [[r, hit, kind] for r, hit, kind in t.sized],
        "roc": [
            {
                "margin": m,
                "false_alarms_per_hour": float(t.fa[g]) / hours,
                "detection_rate": t.detected[g] / t.effective if t.effective else None,
            }
            for g, m in enumerate(margins)
        ],
    }
