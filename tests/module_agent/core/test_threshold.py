"""The thresholds of eq (31) and (53): the rule, its array form, and the detector's use of it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from module_agent.core import FaultDetector, Threshold
from module_agent.core.threshold import rho_array
from tests.helpers import MODEL_1, paper_params, single_module_motion

DEAD = Threshold("dead_zone", epsilon=1e-3, t_c=2.0, rho_c=5e-3)
FIXED = Threshold("fixed", epsilon=1e-3, t_c=2.0, rho_c=5e-3)


@pytest.mark.parametrize(
    ("rule", "abs_e", "t", "want"),
    [
        (DEAD, 0.02, 0.0, 0.021),  # eq (53): |e| + epsilon while converging, so nothing is flagged
        (DEAD, 0.02, 2.0, 0.021),  # up to and including t_c
        (DEAD, 0.02, 2.0 + 1e-9, 5e-3),  # then rho_c
        (FIXED, 0.02, 0.0, 5e-3),  # eq (31): rho_c from the start
        (FIXED, 0.0, 100.0, 5e-3),
    ],
)
def test_rho_is_eq_53_or_31(rule: Threshold, abs_e: float, t: float, want: float) -> None:
    assert rule.rho(abs_e, t) == pytest.approx(want, rel=1e-15)


def test_the_rules_landmarks() -> None:
    assert (DEAD.until, DEAD.initial, DEAD.monitoring_from) == (2.0, 1e-3, 2.0)
    assert (FIXED.until, FIXED.initial, FIXED.monitoring_from) == (-math.inf, 5e-3, 0.0)
    assert DEAD.converging(0.0, 0) and DEAD.converging(2.0, 10) and not DEAD.converging(2.1, 10)
    assert not FIXED.converging(0.0, 0)


def test_the_array_form_is_the_rule_entry_by_entry() -> None:
    rng = np.random.default_rng(4)
    rules = [DEAD, FIXED] * 50
    abs_e, t = rng.uniform(0, 0.02, 100), rng.uniform(0, 4, 100)
    got = rho_array(
        abs_e,
        t,
        np.array([r.epsilon for r in rules]),
        np.array([r.until for r in rules]),
        np.array([r.rho_c for r in rules]),
    )
    np.testing.assert_array_equal(got, [r.rho(a, s) for r, a, s in zip(rules, abs_e, t, strict=True)])


@given(t_c=st.floats(0.0, 1.5), fixed=st.booleans())
def test_the_detector_flags_with_the_rule(t_c: float, fixed: bool) -> None:
    # the per-sample step inlines Threshold.rho for speed: at every sample it must give the same threshold and flag
    params = paper_params(t_c=t_c, rho_c=2e-3, threshold="fixed" if fixed else "dead_zone", theta_hat0=(0.15,) * 4)
    det = FaultDetector(MODEL_1, params)
    m = single_module_motion(2.0, 1e-2, seed=2)
    for k in range(m.t.size):
        flag = det.step(float(m.t[k]), float(m.qd[k]), float(m.tau_s[k]), float(m.tau_cmd[k]))
        if k == 0:
            assert det.threshold == det.thresholds.initial
            continue
        assert det.threshold == det.thresholds.rho(abs(det.e), det.t_elapsed)
        assert flag == (abs(det.e) > det.threshold)
