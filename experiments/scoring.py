"""Scoring a detector's flags against a run's known fault: detection, delay, false alarms.

Shared by the paper's experiments (:mod:`experiments.paper`) and the studies that follow.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["score_module"]

F64 = NDArray[np.float64]


def score_module(t: F64, e: F64, fault: F64, onset: float | None, t_c: float) -> tuple[bool, float | None, int, float]:
    """Detection and false alarms of one module.

    Args:
        t: sample times [s]; e: residual [Nm]; fault: the flag per sample (0/1).
        onset: the fault's onset [s], or ``None`` for a fault-free run.
        t_c: the detector's convergence time, from its first sample [s].

    Returns:
        ``(detected, detection_time, false_alarms_before_onset, max_abs_e_before_onset)``:
        detected means a flag raised at or after the onset; false alarms count the rising edges
        of the flag before the onset (the whole run when there is none); the max |e| is over
        the monitoring part before the onset, after ``t_c``.
    """
    end = onset if onset is not None else math.inf
    before = t < end
    flags = fault.astype(bool)
    rising = flags & ~np.concatenate([[False], flags[:-1]])
    false_alarms = int(np.count_nonzero(rising & before))
    # detected: a flag raised at or after the onset (one still up from before it is a false alarm)
    after = rising & ~before
    detection = float(t[np.argmax(after)]) if after.any() else None
    monitoring = before & (t - t[0] > t_c)
    max_e = float(np.max(np.abs(e[monitoring]))) if monitoring.any() else 0.0
    return detection is not None, detection, false_alarms, max_e
