"""Excitation design: within its limits, starting at rest, harmonics of each joint's own, well conditioned."""

from __future__ import annotations

import math

import numpy as np
import pytest

from module_agent.core.excitation import (
    ExcitationLimits,
    FourierSeries,
    condition_of,
    design_joint,
    harmonics_of,
    nelder_mead,
)

LIMITS = ExcitationLimits(-1.0, 0.6, 2.0, 6.0, torque_limit=2.0, M=1.7e-3, B=0.12, Fc=0.015, Fs=0.0152)
BASE = 2.0 * math.pi / 10.0


def test_the_harmonics_of_joints_never_meet() -> None:
    sets = [set(harmonics_of(k, 7, 5)) for k in range(7)]
    assert all(not (a & b) for i, a in enumerate(sets) for b in sets[i + 1 :])
    assert harmonics_of(1, 3, 3) == (2, 5, 8)


def test_a_design_keeps_its_limits_and_starts_at_rest() -> None:
    series, cond = design_joint(LIMITS, 100.0, BASE, harmonics_of(0, 2, 4), np.random.default_rng(1), starts=3)
    t = np.linspace(0.0, 10.0, 20001)
    q, qd, qdd = series.evaluate(t)
    assert q.min() >= LIMITS.lower - 1e-9 and q.max() <= LIMITS.upper + 1e-9
    assert np.abs(qd).max() <= LIMITS.max_velocity * (1 + 1e-6)
    assert np.abs(qdd).max() <= LIMITS.max_acceleration * (1 + 1e-6)
    tau = LIMITS.M * qdd + LIMITS.B * qd + (LIMITS.Fc + LIMITS.Fs) * np.sign(qd)
    assert np.abs(tau).max() <= 0.8 * 2.0 + 1e-9
    assert qd[0] == pytest.approx(0.0, abs=1e-9) and qdd[0] == pytest.approx(0.0, abs=1e-9)
    # one limit is touched: the scale is the largest that keeps them all
    touched = [
        (q.max() - q.min()) / (LIMITS.upper - LIMITS.lower),
        np.abs(qd).max() / LIMITS.max_velocity,
        np.abs(qdd).max() / LIMITS.max_acceleration,
        np.abs(tau).max() / 1.6,
    ]
    assert max(touched) == pytest.approx(1.0, rel=1e-3)
    # periodic, and better conditioned than a single sine of the base frequency
    q_end, *_ = series.evaluate(np.array([10.0]))
    assert q_end[0] == pytest.approx(q[0], abs=1e-9)
    single = FourierSeries(BASE, (1,), (1.0,), (0.0,), 0.0)
    assert cond < 0.7 * condition_of(single, t, 100.0)  # measured: 3.5 against 6.5


def test_sines_are_the_same_motion() -> None:
    s = FourierSeries(0.7, (1, 3), (0.4, -0.1), (0.2, 0.05), 0.3)
    amps, freqs, phases = s.sines()
    t = np.linspace(0.0, 20.0, 4001)
    q, _, _ = s.evaluate(t)
    # the constant parts: a / w sin - b / w cos has no mean, the offset is the series'
    again = s.offset + sum(A * np.sin(w * t + p) for A, w, p in zip(amps, freqs, phases, strict=True))
    np.testing.assert_allclose(q, again, atol=1e-12)


def test_nelder_mead_finds_a_quadratics_minimum() -> None:
    x, f = nelder_mead(lambda x: float(np.sum((x - np.array([1.0, -2.0, 0.5])) ** 2)), np.zeros(3), 0.5, 400)
    np.testing.assert_allclose(x, [1.0, -2.0, 0.5], atol=1e-5)
    assert f < 1e-9


def test_limits_nothing_can_meet_are_an_error() -> None:
    stuck = ExcitationLimits(-1.0, 1.0, 2.0, 6.0, torque_limit=0.01, M=1.7e-3, B=0.12, Fc=0.015, Fs=0.0152)
    with pytest.raises(ValueError, match="within the limits"):
        design_joint(stuck, 100.0, BASE, (1, 2), np.random.default_rng(0), starts=2, iterations=20)
