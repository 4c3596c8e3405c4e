"""The baselines behind the detector interface, each on a case with a known answer.

- fixed model (Gamma = 0): at the true parameters e = 0, and the estimate never moves;
- eq (30)'s bound: with each parameter within the assumed uncertainty, |e| <= the bound at every sample;
- eq (17)'s acceleration-based residual: a step fault zeta gives e -> (alpha/beta) zeta, as eq (35) says for
  the paper's e, and the fault-free residual is only the differentiation's error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from module_agent.core import AccelerationDetector, FaultDetector, acceleration_residuals
from tests.helpers import MODEL_1, THETA_1, paper_params, single_module_motion

ZETA, T_F = 0.05, 5.0  # a step fault [Nm] at [s]


def residual(det, motion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e, bound, flags = [], [], []
    for t, qd, ts, tc in zip(*motion.lists(), strict=True):
        flags.append(det.step(t, qd, ts, tc))
        e.append(det.e)
        bound.append(det.bound)
    return np.asarray(e), np.asarray(bound), np.asarray(flags)


def test_the_fixed_model_at_the_true_parameters_has_no_error_and_does_not_move() -> None:
    motion = single_module_motion(10.0, 1e-3, seed=1)
    det = FaultDetector(MODEL_1, paper_params(adaptation=False))
    e, _, _ = residual(det, motion)
    assert np.max(np.abs(e)) < 1e-8  # the first-order hold's O(h^2), as the adaptive detector's test
    assert det.theta_hat == THETA_1


def test_the_fixed_model_does_not_adapt_where_the_paper_does() -> None:
    motion = single_module_motion(20.0, 1e-3, seed=2)
    off = tuple(x * k for x, k in zip(THETA_1, (1.3, 0.7, 1.0, 1.0), strict=True))
    fixed = FaultDetector(MODEL_1, paper_params(theta_hat0=off, adaptation=False))
    adaptive = FaultDetector(MODEL_1, paper_params(theta_hat0=off))
    e_fixed, _, _ = residual(fixed, motion)
    e_adaptive, _, _ = residual(adaptive, motion)
    assert fixed.theta_hat == off and adaptive.theta_hat != off
    late = motion.t > 15.0
    assert np.max(np.abs(e_adaptive[late])) < np.max(np.abs(e_fixed[late]))


def test_eq_30s_bound_holds_the_error_of_parameters_within_the_uncertainty() -> None:
    # B and Fc off by 20 % (they enter linearly, so e = Y_f theta_tilde exactly up to the hold's O(h^2));
    # |theta_tilde_j| = 0.2 |theta_j| <= 0.3 |theta_hat0_j|: eq (30)'s bound holds |e| at every sample
    motion = single_module_motion(10.0, 1e-3, seed=3)
    off = tuple(x * k for x, k in zip(THETA_1, (1.2, 0.8, 1.0, 1.0), strict=True))
    det = FaultDetector(MODEL_1, paper_params(theta_hat0=off, adaptation=False, uncertainty=0.3, threshold="fixed"))
    e, bound, flags = residual(det, motion)
    assert np.all(np.abs(e) <= bound + 1e-9)
    assert np.max(np.abs(e)) > 0.15 * np.max(bound)  # not a vacuous bound (a sum of magnitudes: measured 0.26)
    assert not flags.any()  # threshold = rho_c + bound: no alarm from the model error alone


def test_eq_30s_bound_with_half_widths_of_its_own_and_a_structural_term() -> None:
    """An identification's bound: |theta_tilde_j| within its own half-width holds |e| within the bound, and the
    structural term adds to the bound at every sample."""
    motion = single_module_motion(10.0, 1e-3, seed=3)
    off = tuple(x * k for x, k in zip(THETA_1, (1.2, 0.8, 1.0, 1.0), strict=True))
    half = tuple(abs(a - b) for a, b in zip(off, THETA_1, strict=True))
    base = {"theta_hat0": off, "adaptation": False, "threshold": "fixed"}
    plain = FaultDetector(MODEL_1, paper_params(**base, uncertainty_abs=half))
    offset = FaultDetector(MODEL_1, paper_params(**base, uncertainty_abs=half, bound_offset=1e-3))
    e, bound, _ = residual(plain, motion)
    _, bound_off, _ = residual(offset, motion)
    late = motion.t > 0.5
    assert np.all(np.abs(e[late]) <= bound[late] + 1e-9)
    np.testing.assert_allclose(bound_off[late] - bound[late], 1e-3, rtol=1e-12)


def test_eq_30s_bound_does_not_hide_a_fault() -> None:
    motion = single_module_motion(10.0, 1e-3, seed=3, extra_torque=lambda t: np.where(t >= T_F, 0.2, 0.0))
    off = tuple(x * k for x, k in zip(THETA_1, (1.2, 0.8, 1.0, 1.0), strict=True))
    det = FaultDetector(MODEL_1, paper_params(theta_hat0=off, adaptation=False, uncertainty=0.3, threshold="fixed"))
    _, _, flags = residual(det, motion)
    assert not flags[motion.t < T_F].any() and flags[motion.t > T_F + 0.5].any()


def test_the_acceleration_residual_of_a_step_is_eq_35s() -> None:
    # the exact model, a step of ZETA in the command at T_F: e -> (alpha/beta) ZETA (1 - exp(-beta (t - T_F)));
    # the dirty derivative's error on the smooth motion stays below 2 % of the step's response (measured 0.4 %)
    motion = single_module_motion(8.0, 1e-3, seed=4, extra_torque=lambda t: np.where(t >= T_F, ZETA, 0.0))
    params = paper_params(adaptation=False, derivative_cutoff=200.0)
    e, _, _ = residual(AccelerationDetector(MODEL_1, params), motion)
    after = motion.t > T_F + 0.5
    want = (params.alpha / params.beta) * ZETA * (1.0 - np.exp(-params.beta * (motion.t[after] - T_F)))
    np.testing.assert_allclose(e[after], want, atol=0.02 * (params.alpha / params.beta) * ZETA)
    before = (motion.t > 1.0) & (motion.t < T_F)
    assert np.max(np.abs(e[before])) < 0.02 * (params.alpha / params.beta) * ZETA


def test_the_acceleration_detector_resumes_from_its_snapshot() -> None:
    motion = single_module_motion(2.0, 1e-3, seed=6)
    params = paper_params(adaptation=False)
    a, b = AccelerationDetector(MODEL_1, params), AccelerationDetector(MODEL_1, params)
    t, qd, ts, tc = motion.lists()
    for k in range(1000):
        a.step(t[k], qd[k], ts[k], tc[k])
    b.restore(a.snapshot())
    for k in range(1000, len(t)):
        assert a.step(t[k], qd[k], ts[k], tc[k]) == b.step(t[k], qd[k], ts[k], tc[k])
        assert a.e == b.e
    with pytest.raises(ValueError, match="lacks"):
        b.restore({"e": 0.0})
    assert math.isfinite(b.e)


def test_the_batch_acceleration_residual_is_the_per_sample_one() -> None:
    # three detectors on three motions (one with jittered sampling), other gains and cut-offs
    motions = [
        single_module_motion(3.0, 1e-3, seed=4),
        single_module_motion(3.0, 1e-3, seed=5, jitter=0.2),
        single_module_motion(3.0, 1e-3, seed=6, extra_torque=lambda t: 0.05 * (t > 1.5)),
    ]
    params = [
        paper_params(adaptation=False),
        paper_params(adaptation=False, alpha=2.0, beta=20.0, derivative_cutoff=50.0),
        paper_params(adaptation=False, theta_hat0=tuple(1.2 * x for x in THETA_1)),
    ]
    e_b, tau_f_b = acceleration_residuals(
        [MODEL_1] * 3,
        params,
        *(np.column_stack([getattr(m, name) for m in motions]) for name in ("t", "qd", "tau_s", "tau_cmd")),
    )
    for j, (motion, p) in enumerate(zip(motions, params, strict=True)):
        det = AccelerationDetector(MODEL_1, p)
        e, tau_f = [], []
        for t, qd, ts, tc in zip(*motion.lists(), strict=True):
            det.step(t, qd, ts, tc)
            e.append(det.e)
            tau_f.append(det.tau_f)
        # the per-sample form reuses the filter's coefficients for intervals within H_RTOL = 1e-9 of each
        # other, the batch form computes them per interval: they agree to that relative tolerance
        np.testing.assert_allclose(e_b[:, j], e, rtol=0, atol=1e-9 * np.max(np.abs(e)))
        np.testing.assert_allclose(tau_f_b[:, j], tau_f, rtol=0, atol=1e-9 * np.max(np.abs(tau_f)))
