"""Replaying a module's recorded samples through its detector (what ``mrr detect`` runs per module).

Kept light on purpose: it imports the numpy-only core and the CSV formatting, not the
configuration layer, so the worker processes of ``mrr detect --jobs`` start quickly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrr_contract.errors import RejectedSampleError, SampleError
from mrr_contract.logs import format_residual_rows

from .core import Detector, Diagnosis, Threshold, diagnose_flag

__all__ = ["ModuleSummary", "ReplayTask", "detect_and_format", "detect_rows", "run_detector", "summarize"]

F64 = NDArray[np.float64]
# (maker of a fresh detector, module id, t, qd, tau_s, tau_cmd)
ReplayTask = tuple[Callable[[], Detector], int, F64, F64, F64, F64]


@dataclass(frozen=True)
class ModuleSummary:
    """Outcome of detection on one module of a log.

    Attributes:
        module: module id.
        samples: rows of this module.
        first_fault_time: time of the first flagged sample [s], or ``None``.
        fault_samples: number of flagged samples.
        max_abs_e: largest ``|e|`` over the log [Nm].
        max_abs_e_monitoring: largest ``|e|`` after ``t_c`` and before the first fault [Nm].
        max_threshold_used: largest ``|e| / threshold`` over that span (1 flags): with eq (31)'s bound the
            threshold is ``rho_c + b(t)``, so ``|e|`` alone may exceed ``rho_c`` without a flag.
        t_c: convergence time used [s], from the module's first sample.
        rho_c: threshold after ``t_c`` [Nm].
        t_start: time of the module's first sample [s].
        diagnosis: what the flagged fault looks like (:func:`module_agent.core.diagnose`) from the module's
            own residual, when a flag rose at least a second after the module's first sample; else ``None``.
    """

    module: int
    samples: int
    first_fault_time: float | None
    fault_samples: int
    max_abs_e: float
    max_abs_e_monitoring: float
    max_threshold_used: float
    t_c: float
    rho_c: float
    t_start: float
    diagnosis: Diagnosis | None = None


def run_detector(
    det: Detector, module_id: int, t: list[float], qd: list[float], tau_s: list[float], tau_cmd: list[float]
) -> list[tuple[float, ...]]:
    """Step ``det`` through one module's samples; one residual row per sample (``RESIDUAL_COLUMNS``).

    Raises:
        RejectedSampleError: the detector refused sample ``index`` (its reason attached).
    """
    step = det.step
    out: list[tuple[float, ...]] = []
    append = out.append
    k = 0
    try:
        for k in range(len(t)):
            flag = step(t[k], qd[k], tau_s[k], tau_cmd[k])
            append((t[k], module_id, det.e, det.threshold, flag, det.tau_f, det.tau_f_hat, *det.theta_hat))
    except SampleError as exc:
        raise RejectedSampleError(k, module_id, str(exc)) from None
    return out


def detect_rows(
    make: Callable[[], Detector], module_id: int, t: F64, qd: F64, tau_s: F64, tau_cmd: F64
) -> tuple[list[tuple[float, ...]], ModuleSummary]:
    """A fresh detector over one module's samples (arrays in time order): its rows and summary."""
    det = make()
    rows = run_detector(det, module_id, t.tolist(), qd.tolist(), tau_s.tolist(), tau_cmd.tolist())
    summary = summarize(module_id, rows, det.thresholds)
    if summary.first_fault_time is not None:
        e = np.fromiter((row[2] for row in rows), dtype=np.float64, count=len(rows))
        try:
            found = diagnose_flag(t, e, qd, tau_s, tau_cmd, det.model, det.params, summary.first_fault_time)
        except ValueError:  # flagged too soon after the first sample for a fault-free baseline
            found = None
        summary = dataclasses.replace(summary, diagnosis=found)
    return rows, summary


def detect_and_format(task: ReplayTask) -> tuple[int, list[str], ModuleSummary]:
    """Detect one module and format its residual lines (runs in a spawned worker when jobs > 1)."""
    make, mid, t, qd, tau_s, tau_cmd = task
    rows, summary = detect_rows(make, mid, t, qd, tau_s, tau_cmd)
    return mid, format_residual_rows(rows), summary


def summarize(module_id: int, res: list[tuple[float, ...]], thresholds: Threshold) -> ModuleSummary:
    """Per-module outcome of a replay (first fault, max |e|, ...)."""
    cols = list(zip(*res, strict=True))
    t = np.asarray(cols[0], dtype=np.float64)
    abs_e = np.abs(np.asarray(cols[2], dtype=np.float64))
    threshold = np.asarray(cols[3], dtype=np.float64)
    flags = np.asarray(cols[4], dtype=bool)
    t0 = float(t[0])
    flagged = np.flatnonzero(flags)
    first = float(t[flagged[0]]) if flagged.size else None
    t_mon = t0 + thresholds.monitoring_from
    end = first if first is not None else math.inf
    span = (t > t_mon) & (t < end)
    mon = abs_e[span]
    with np.errstate(divide="ignore", invalid="ignore"):  # an infinite threshold (before t_c) uses nothing
        used = np.where(np.isfinite(threshold[span]), mon / threshold[span], 0.0)
    return ModuleSummary(
        module=module_id,
        samples=len(res),
        first_fault_time=first,
        fault_samples=int(flagged.size),
        max_abs_e=float(abs_e.max()),
        max_abs_e_monitoring=float(mon.max()) if mon.size else 0.0,
        max_threshold_used=float(used.max()) if used.size else 0.0,
        t_c=thresholds.t_c,
        rho_c=thresholds.rho_c,
        t_start=t0,
    )
