"""Calibration of t_c and rho_c (eq 53) from fault-free residuals."""

from __future__ import annotations

import numpy as np
import pytest

from module_agent.core import calibrate_residual
from module_agent.core.calibration import settling


def decaying_run(tau: float, floor: float, duration: float = 60.0, h: float = 1e-3, seed: int = 0):
    """|e| = 0.01 exp(-t/tau) plus a bounded steady ripple of amplitude ``floor``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, h)
    e = 0.01 * np.exp(-t / tau) + floor * np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 6))
    return t, e


def test_settling_of_a_known_decay() -> None:
    # steady level ~ floor (the ripple's amplitude); settled once 0.01 exp(-t/tau) + floor <= 2 floor
    tau, floor = 3.0, 1e-4
    t, e = decaying_run(tau, floor)
    t_settle, e_steady = settling(t, e, steady_fraction=0.25, settle_factor=2.0)
    assert e_steady == pytest.approx(floor, rel=1e-3)
    want = tau * np.log(0.01 / floor)  # where the decay equals the floor
    assert want - 0.5 < t_settle < want + 0.1


def test_rho_c_covers_every_run_after_t_c_with_the_margin() -> None:
    runs = [decaying_run(tau, floor, seed=i) for i, (tau, floor) in enumerate([(2.0, 1e-4), (4.0, 2e-4), (3.0, 5e-5)])]
    cal = calibrate_residual(runs, margin=1.5, time_margin=1.2)
    assert cal.runs == 3
    assert cal.rho_c == pytest.approx(1.5 * cal.e_after_tc)
    assert cal.t_c == pytest.approx(1.2 * cal.t_settle)
    for t, e in runs:
        after = t >= cal.t_c
        assert np.max(np.abs(e[after])) <= cal.rho_c / 1.5 + 1e-15
    # the slowest run decides t_c
    assert cal.t_settle == max(settling(t, e)[0] for t, e in runs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"margin": 1.0}, "margin must be > 1"),
        ({"time_margin": 0.9}, "time_margin must be >= 1"),
        ({"settle_factor": 0.5}, "settle_factor must be >= 1"),
        ({"steady_fraction": 1.0}, "steady_fraction"),
    ],
)
def test_bad_calibration_settings_are_named(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        calibrate_residual([decaying_run(2.0, 1e-4)], **kwargs)


def test_zero_residual_cannot_set_a_threshold() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    with pytest.raises(ValueError, match="nothing to set rho_c on"):
        calibrate_residual([(t, np.zeros_like(t))])


def test_a_floor_is_the_threshold_when_the_computed_bound_covers_everything() -> None:
    # eq (30)'s bound b >= |e| everywhere: |e| - b <= 0, and rho_c is the floor, not 0 or an error
    t = np.arange(0.0, 10.0, 0.01)
    cal = calibrate_residual([(t, np.zeros_like(t))], fixed=True, floor=1e-3)
    assert cal.rho_c == 1e-3 and cal.t_c == 0.0
    # above the floor the margin rule holds as before
    assert calibrate_residual([(t, np.full_like(t, 0.002))], fixed=True, floor=1e-3).rho_c == pytest.approx(0.003)
