"""Calibration of t_c and rho_c (eq 53) from fault-free residuals."""

from __future__ import annotations

import numpy as np
import pytest

from module_agent.core import calibrate_residual
from module_agent.core.calibration import block_maxima, gumbel_l_moments, settling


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


def test_block_maxima_of_a_known_signal() -> None:
    t = np.arange(0.0, 3.5, 0.25)  # 3 whole 1-s stretches and half of a fourth, left out
    e = np.arange(t.size, dtype=float)
    np.testing.assert_array_equal(block_maxima(t, e, 1.0), [3.0, 7.0, 11.0])


def test_the_gumbel_law_is_recovered_by_l_moments() -> None:
    # 20 000 draws: the L-moment estimators' standard errors are about 0.8 % of the scale for both parameters
    x = np.random.default_rng(7).gumbel(2.0, 0.5, 20_000)
    mu, scale = gumbel_l_moments(x)
    assert mu == pytest.approx(2.0, abs=0.02) and scale == pytest.approx(0.5, rel=0.03)


def test_a_tail_model_sets_rho_c_at_the_return_level_of_its_block_maxima() -> None:
    """One sample per 1-s stretch drawn from a known Gumbel law, the others below it: rho_c is the level a stretch's
    maximum passes once in 1000 h, mu - s ln(-ln(1 - 1 / 3.6e6)), to the estimators' error."""
    rng = np.random.default_rng(11)
    h, seconds = 0.01, 4000
    t = np.arange(0.0, seconds, h)
    e = np.zeros_like(t)
    e[:: int(1 / h)] = rng.gumbel(1e-3, 2e-4, seconds)
    cal = calibrate_residual([(t, e)], fixed=True, tail_hours=1000.0)
    want = 1e-3 - 2e-4 * np.log(-np.log1p(-1.0 / 3.6e6))  # 1e-3 + 15.1 x 2e-4
    # the scale's estimate is within about 3 % here (4000 maxima), and the level 15 scales out
    assert cal.rho_c == pytest.approx(want, rel=0.06)
    # the last stretch ends a sample short of whole (t ends at 3999.99 s): left out
    assert cal.rho_c > cal.e_after_tc and cal.tail_hours == 1000.0 and cal.blocks == seconds - 1
    # a longer return period, a higher level; a margin plays no part
    assert calibrate_residual([(t, e)], fixed=True, tail_hours=1e5).rho_c > cal.rho_c
    assert calibrate_residual([(t, e)], fixed=True, tail_hours=1000.0, margin=3.0).rho_c == cal.rho_c


def test_a_tail_model_never_goes_below_what_the_runs_showed_and_needs_enough_stretches() -> None:
    t = np.arange(0.0, 30.0, 0.01)
    e = np.full_like(t, 1e-3)
    e[1500] = 5e-3  # one spike no law of the other stretches' maxima reaches
    cal = calibrate_residual([(t, e)], fixed=True, tail_hours=1.0)
    assert cal.rho_c >= 5e-3
    with pytest.raises(ValueError, match="at least 20 stretches of 1 s after t_c"):
        calibrate_residual([(t[:1000], e[:1000])], fixed=True, tail_hours=1000.0)
