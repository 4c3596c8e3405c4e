"""Replaying a module's recorded samples through its detector (what ``mrr detect`` runs per module).

Kept light on purpose: it imports the numpy-only core and the CSV formatting, not the
configuration layer, so the worker processes of ``mrr detect --jobs`` start quickly.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrr_contract.errors import RejectedSampleError, SampleError
from mrr_contract.logs import RESIDUAL_COLUMNS, format_residual_table

from .compiled import run_detector_arrays
from .core import Detector, Diagnosis, Threshold, diagnose_flag, longest_flag_episode, warm_up_note

__all__ = [
    "ModuleSummary",
    "ReplayTask",
    "detect_and_format",
    "detect_rows",
    "detect_table",
    "detector_table",
    "run_detector",
    "summarize",
    "table_rows",
]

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
        longest_flag: the longest flag episode (flagged samples less than ``FLAG_GAP`` apart) from the first
            flag on [s]: what the supervisor's own-evidence rule reads.
        diagnosis_note: why the diagnosis may differ from a live agent's (the log starts too close before the
            flag, :func:`module_agent.core.warm_up_note`), or ``""``.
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
    longest_flag: float = 0.0
    diagnosis_note: str = ""


def run_detector(
    det: Detector,
    module_id: int,
    t: list[float],
    qd: list[float],
    tau_s: list[float],
    tau_cmd: list[float],
    first: int = 0,
) -> list[tuple[float, ...]]:
    """Step ``det`` through one module's samples; one residual row per sample (``RESIDUAL_COLUMNS``).

    Raises:
        RejectedSampleError: the detector refused sample ``first + index`` of the module (its reason attached).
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
        raise RejectedSampleError(first + k, module_id, str(exc)) from None
    return out


def detector_table(
    det: Detector,
    module_id: int,
    t: F64,
    qd: F64,
    tau_s: F64,
    tau_cmd: F64,
    into: F64 | None = None,
    rows: slice | NDArray[np.intp] | None = None,
) -> F64:
    """Step ``det`` through one module's samples: its residual table, a row per column of ``RESIDUAL_COLUMNS``
    and a column per sample.

    With ``into`` (a row per column of ``RESIDUAL_COLUMNS`` and one spare, a column per row of a log) the
    module's samples are written to its columns ``rows`` of it instead (its rows in the log, other
    modules' between them: a slice where the modules take turns, else their indices), and its columns
    of ``into``'s first rows are returned (a view for a slice).

    The compiled kernel (:mod:`module_agent.compiled`, the default) runs the paper's detector when it can;
    from a sample it refuses on, and for every other detector, the detector's own ``step`` does, so
    the errors are the pure form's.

    Raises:
        RejectedSampleError: the detector refused sample ``index`` (its reason attached).
    """
    T = t.shape[0]
    width = len(RESIDUAL_COLUMNS)
    # the spare row takes eq (30)'s bound, which the kernel writes after the residual columns
    table = np.empty((width + 1, T)) if into is None else into
    cols = slice(None) if rows is None else rows
    if isinstance(cols, slice):
        # the kernel writes the module's columns through a strided view (no index array to follow)
        fast = run_detector_arrays(det, t, qd, tau_s, tau_cmd, out=table[2:, cols])
    else:
        fast = run_detector_arrays(det, t, qd, tau_s, tau_cmd, out=table[2:], at=cols)
    taken = 0 if fast is None else fast[1]
    if taken < T:
        tail = [x[taken:].tolist() for x in (t, qd, tau_s, tau_cmd)]
        rest = np.asarray(run_detector(det, module_id, tail[0], tail[1], tail[2], tail[3], first=taken)).T
        if isinstance(cols, slice):
            table[:width, cols][:, taken:] = rest
        else:
            table[:width, cols[taken:]] = rest
    table[0, cols] = t
    table[1, cols] = module_id
    return table[:width, cols]


def detect_table(
    make: Callable[[], Detector],
    module_id: int,
    t: F64,
    qd: F64,
    tau_s: F64,
    tau_cmd: F64,
    into: F64 | None = None,
    rows: slice | NDArray[np.intp] | None = None,
) -> tuple[F64, ModuleSummary]:
    """A fresh detector over one module's samples (arrays in time order): its residual table and summary.

    ``into`` and ``rows`` as for :func:`detector_table`.
    """
    det = make()
    table = detector_table(det, module_id, t, qd, tau_s, tau_cmd, into, rows)
    summary = summarize(module_id, table, det.thresholds)
    if summary.first_fault_time is not None:
        try:
            found = diagnose_flag(t, table[2], qd, tau_s, tau_cmd, det.model, det.params, summary.first_fault_time)
        except ValueError:  # flagged too soon after the first sample for a fault-free baseline
            found = None
        note = warm_up_note(summary.t_start, summary.first_fault_time, det.params.beta) if found is not None else ""
        summary = dataclasses.replace(summary, diagnosis=found, diagnosis_note=note)
    return table, summary


def detect_rows(
    make: Callable[[], Detector], module_id: int, t: F64, qd: F64, tau_s: F64, tau_cmd: F64
) -> tuple[list[tuple[float, ...]], ModuleSummary]:
    """:func:`detect_table`, the table as rows (tuples of ``RESIDUAL_COLUMNS``)."""
    table, summary = detect_table(make, module_id, t, qd, tau_s, tau_cmd)
    return table_rows(table), summary


def table_rows(table: F64) -> list[tuple[float, ...]]:
    """Residual table to rows; the module id and the flag as ints (what the CSV and the pure form give)."""
    rows = table.T.tolist()
    return [(r[0], int(r[1]), *r[2:4], int(r[4]), *r[5:]) for r in rows]


def detect_and_format(task: ReplayTask) -> tuple[int, list[str], ModuleSummary]:
    """Detect one module and format its residual lines (runs in a spawned worker when jobs > 1)."""
    make, mid, t, qd, tau_s, tau_cmd = task
    table, summary = detect_table(make, mid, t, qd, tau_s, tau_cmd)
    return mid, format_residual_table(table), summary


def summarize(module_id: int, res: F64 | Sequence[tuple[float, ...]], thresholds: Threshold) -> ModuleSummary:
    """Per-module outcome of a replay (first fault, max |e|, ...), from its residual table (an array, as
    :func:`detector_table` gives it) or its rows (a sequence of ``RESIDUAL_COLUMNS`` tuples)."""
    table = res if isinstance(res, np.ndarray) else np.asarray(res, dtype=np.float64).T
    t = table[0]
    abs_e = np.abs(table[2])
    threshold = table[3]
    flags = table[4] != 0.0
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
        samples=int(table.shape[1]),
        first_fault_time=first,
        fault_samples=int(flagged.size),
        max_abs_e=float(abs_e.max()),
        max_abs_e_monitoring=float(mon.max()) if mon.size else 0.0,
        max_threshold_used=float(used.max()) if used.size else 0.0,
        t_c=thresholds.t_c,
        rho_c=thresholds.rho_c,
        t_start=t0,
        longest_flag=longest_flag_episode(t, flags),
    )
