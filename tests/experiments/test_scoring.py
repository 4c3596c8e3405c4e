"""Scoring flags against a known fault: detection, delay, false alarms, the margin before the onset."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.scoring import score_module


@pytest.mark.parametrize(
    ("flags", "onset", "want"),
    [
        # (flag per sample at t = 0..9, onset, (detected, detection_time, false_alarms))
        ([0, 0, 0, 0, 0, 0, 1, 1, 0, 0], 5.0, (True, 6.0, 0)),
        ([0, 0, 0, 0, 0, 1, 1, 1, 0, 0], 5.0, (True, 5.0, 0)),  # flag exactly at the onset
        ([0, 1, 0, 1, 1, 1, 1, 0, 0, 0], 5.0, (False, None, 2)),  # up from before the onset: a false alarm
        ([0, 1, 0, 0, 0, 0, 0, 0, 1, 0], None, (False, None, 2)),  # no fault: every flag is a false alarm
        ([0] * 10, 5.0, (False, None, 0)),
    ],
)
def test_score_module_table(flags, onset, want) -> None:
    t = np.arange(10.0)
    e = np.arange(10.0) * 0.1
    detected, t_det, false_alarms, max_e = score_module(t, e, np.asarray(flags, dtype=float), onset, t_c=1.0)
    assert (detected, t_det, false_alarms) == want
    # max |e| over the monitoring part before the onset (after t_c)
    assert max_e == pytest.approx(0.4 if onset == 5.0 else 0.9)
