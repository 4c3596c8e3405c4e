"""The per-sample detector against the paper's closed forms (eq 25-35, 53)."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from module_agent.core import FaultDetector
from mrr_contract.errors import DetectorStateError, NonFiniteSampleError, SampleOrderError, SampleRangeError
from mrr_contract.friction import friction_torque
from tests.helpers import MODEL_1, THETA_1, paper_params, single_module_motion


def run(det: FaultDetector, motion) -> dict[str, np.ndarray]:
    out: dict[str, list[Any]] = {"e": [], "threshold": [], "fault": [], "theta": []}
    for t, qd, ts, tc in zip(*motion.lists(), strict=True):
        det.step(t, qd, ts, tc)
        out["e"].append(det.e)
        out["threshold"].append(det.threshold)
        out["fault"].append(det.fault)
        out["theta"].append(det.theta_hat)
    return {k: np.asarray(v) for k, v in out.items()}


# ------------------------------------------------------------------ consistency, eq (27)
@pytest.mark.parametrize("jitter", [0.0, 0.8])
def test_true_parameters_give_zero_error_up_to_discretization(jitter: float) -> None:
    # eq (27): with theta_hat = theta and delta = 0, e = 0 in exact arithmetic. What remains is the
    # first-order-hold error, O(h^2): at h = 1 ms it is ~2e-10 Nm against tau_f ~ 1e-2 Nm; the bound
    # 1e-8 Nm is 50x that and 1e-6 of the signal.
    motion = single_module_motion(30.0, 1e-3, jitter=jitter, seed=1)
    res = run(FaultDetector(MODEL_1, paper_params()), motion)
    assert np.max(np.abs(res["e"])) < 1e-8
    # the estimate does not move off the truth (relative 1e-6)
    np.testing.assert_allclose(res["theta"][-1], THETA_1, rtol=1e-6)


def test_discretization_error_is_second_order() -> None:
    # halving h divides the consistency error by ~4 (first-order hold is second-order accurate);
    # the smooth part of the motion dominates, the sign changes of sat(qd) add O(h^2) kinks too
    errs = []
    for h in (2e-3, 1e-3):
        motion = single_module_motion(20.0, h, seed=2, amplitudes=(0.8,), frequencies=(0.5,))
        res = run(FaultDetector(MODEL_1, paper_params()), motion)
        errs.append(np.max(np.abs(res["e"])))
    assert 3.0 < errs[0] / errs[1] < 5.0


# ------------------------------------------------------------------ step fault, eq (35)
ZETA = 0.05  # [Nm]
T_F = 10.0  # [s]


@pytest.mark.parametrize(
    ("gamma", "window", "tolerance"),
    [
        # adaptation practically off: only the sampling remains. The first-order hold sees the step at
        # T_f as a ramp over the preceding interval, i.e. half a sample early: an error below
        # alpha zeta h / 2 = 0.5 % of (alpha/beta) zeta at h = 1 ms. Tolerance 1 %.
        (1e-9, 1.0, 0.01),
        # the paper's Gamma: the adaptation absorbs part of the fault into theta_hat
        # (measured: 2.4 % of (alpha/beta) zeta after 0.3 s, 7.6 % after 0.5 s). Tolerance 6 % over 0.3 s.
        (None, 0.3, 0.06),
    ],
)
def test_step_fault_follows_the_filtered_fault_signal(gamma, window, tolerance) -> None:
    # eq (35) with theta_tilde = 0, delta = 0: e = zeta_f = (alpha/beta) zeta (1 - exp(-beta (t - T_f)))
    kw = {} if gamma is None else {"Gamma": tuple(tuple(gamma if i == j else 0.0 for j in range(4)) for i in range(4))}
    p = paper_params(**kw)
    motion = single_module_motion(T_F + window, 1e-3, seed=3, extra_torque=lambda t: np.where(t >= T_F, ZETA, 0.0))
    res = run(FaultDetector(MODEL_1, p), motion)
    after = motion.t >= T_F
    dt = motion.t[after] - T_F
    want = p.alpha / p.beta * ZETA * (1.0 - np.exp(-p.beta * dt))
    assert np.max(np.abs(res["e"][after] - want)) < tolerance * p.alpha / p.beta * ZETA
    assert np.max(np.abs(res["e"][~after])) < 1e-8


@pytest.mark.parametrize("rho_c", [1e-3, 2.5e-3, 4e-3])
def test_dead_zone_fires_after_the_closed_form_delay(rho_c: float) -> None:
    # first crossing of rho_c by zeta_f: T_f - (1/beta) ln(1 - rho beta / (alpha zeta)). Sampled at
    # h = 1 ms, with the hold's half-sample lead and the adaptation's slight lag, the first flagged
    # sample is within [-1, +2] samples of that instant
    p = paper_params(t_c=2.0, rho_c=rho_c)
    motion = single_module_motion(T_F + 1.0, 1e-3, seed=4, extra_torque=lambda t: np.where(t >= T_F, ZETA, 0.0))
    res = run(FaultDetector(MODEL_1, p), motion)
    first = motion.t[np.argmax(res["fault"])]
    assert res["fault"].any() and not res["fault"][motion.t < T_F].any()
    delay = -math.log(1.0 - rho_c * p.beta / (p.alpha * ZETA)) / p.beta
    assert T_F + delay - 1e-3 <= first <= T_F + delay + 2e-3


def test_flag_never_fires_before_t_c_even_with_a_fault() -> None:
    p = paper_params(t_c=12.0, rho_c=1e-3)
    motion = single_module_motion(14.0, 1e-3, seed=5, extra_torque=lambda t: np.where(t >= T_F, ZETA, 0.0))
    res = run(FaultDetector(MODEL_1, p), motion)
    assert not res["fault"][motion.t <= 12.0].any()
    # before t_c the threshold tracks |e| + epsilon (eq 53)
    before = motion.t <= 12.0
    np.testing.assert_allclose(res["threshold"][before][1:], np.abs(res["e"][before][1:]) + p.epsilon)
    assert res["fault"][motion.t > 12.0].all()


def test_fixed_threshold_eq_31_can_fire_at_once() -> None:
    p = paper_params(threshold="fixed", rho_c=1e-3, t_c=100.0)
    motion = single_module_motion(T_F + 0.5, 1e-3, seed=6, extra_torque=lambda t: np.where(t >= T_F, ZETA, 0.0))
    res = run(FaultDetector(MODEL_1, p), motion)
    assert (res["threshold"] == 1e-3).all()
    assert res["fault"].any() and motion.t[np.argmax(res["fault"])] < T_F + 0.05


# ------------------------------------------------------------------ adaptation, eq (33)-(34)
EXCITING: dict[str, Any] = {"amplitudes": (1.0, 0.4, 0.2), "frequencies": (1.1, 3.7, 7.3)}


@pytest.mark.parametrize("scale", [(1.3, 0.7, 1.3, 0.7), (0.7, 1.3, 0.7, 1.3)])
def test_estimate_converges_from_30_percent_off(scale: tuple[float, ...]) -> None:
    # Section IV: theta_hat(0) at +-30 %. On an exciting motion e shrinks and B, Fc approach the truth
    # (measured after 200 s: B within 0.5 %, Fc within 1.6 %, max |e| down 35-53x). Fs and Ftau act only
    # near qd = 0 and are barely excited, as in any gradient estimator: no claim on them.
    theta0 = tuple(x * k for x, k in zip(THETA_1, scale, strict=True))
    motion = single_module_motion(200.0, 1e-3, seed=7, **EXCITING)
    res = run(FaultDetector(MODEL_1, paper_params(theta_hat0=theta0)), motion)
    e = np.abs(res["e"])
    first, last = e[(motion.t > 1) & (motion.t < 11)].max(), e[motion.t > 190].max()
    assert last < first / 10
    B, Fc = res["theta"][-1][:2]
    assert B == pytest.approx(THETA_1[0], rel=0.03)
    assert Fc == pytest.approx(THETA_1[1], rel=0.05)


def test_sigma_modification_bounds_the_estimate_under_a_bounded_coupling() -> None:
    # eq (35): a coupling torque delta from other modules acts as a modelling error. Here a large one
    # (Ioannou's drift-inducing shape, |delta| <= 5 Nm) on a weakly exciting motion (qd ~ t^-1/2).
    # A module with small Ftau makes |theta| ~ 0.12, so M0 = 1 is above |theta| and reachable.
    # Without the sigma-modification (M0 huge) |theta_hat| wanders up to ~1.99 (measured); with M0 = 1
    # the leakage engages (sigma_s up to ~0.016) and holds it near M0 (measured peak ~1.16), below
    # 2 M0 throughout, and finite.
    h, T = 0.05, 6000.0
    t = np.arange(0.0, T, h)
    qd = (1 + t) ** -0.5
    qdd = -0.5 * (1 + t) ** -1.5
    tau_s = 0.5 * np.sin(0.37 * t)
    theta = (0.12, 0.015, 0.0, 0.0)
    delta = 5.0 * (1 + t) ** -0.25 * (1.25 - 2 * (1 + t) ** -1)
    m = MODEL_1
    tau = m.M * qdd + friction_torque(qd, tau_s, theta, m.g1, m.g2) + tau_s / m.gear_ratio + delta
    G = tuple(tuple((50.0 if i < 2 else 1.0) if i == j else 0.0 for j in range(4)) for i in range(4))
    peaks, sigmas = {}, {}
    for M0 in (1e9, 1.0):
        det = FaultDetector(m, paper_params(theta_hat0=theta, M0=M0, Gamma=G))
        peak = sigma = 0.0
        for k in range(t.size):
            det.step(float(t[k]), float(qd[k]), float(tau_s[k]), float(tau[k]))
            peak = max(peak, math.hypot(*det.theta_hat))
            sigma = max(sigma, det.sigma_s)
        assert all(math.isfinite(x) for x in det.theta_hat)
        peaks[M0], sigmas[M0] = peak, sigma
    assert sigmas[1e9] == 0.0 and sigmas[1.0] > 0.0
    assert peaks[1e9] > 1.5 * 1.0  # well past M0: the drift the leakage is there to stop
    assert peaks[1.0] <= 2 * 1.0
    assert peaks[1.0] < 0.8 * peaks[1e9]


def test_sigma_modification_pulls_a_large_estimate_back() -> None:
    # eq (34): above 2 M0 the leakage is sigma0 Gamma theta_hat; with no excitation (qd = 0) it alone
    # acts, and brings |theta_hat| from 4 M0 below 2 M0 within ln(2)/(sigma0 min Gamma) ~ 3.5 s
    p = paper_params(theta_hat0=(100.0, 100.0, 100.0, 100.0), M0=50.0)
    det = FaultDetector(MODEL_1, p)
    norms = []
    for k in range(3001):
        det.step(k * 1e-2, 0.0, 0.2, 0.002)
        norms.append(math.hypot(*det.theta_hat))
    assert norms[0] == pytest.approx(200.0, rel=1e-3)
    assert norms[-1] < 2 * p.M0
    # sigma_s = 0 below M0: leakage never takes the estimate below M0
    assert min(norms) >= p.M0 * (1 - 1e-9)
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(norms))


# ------------------------------------------------------------------ inspection and bad samples
def test_every_intermediate_is_inspectable_and_consistent() -> None:
    det = FaultDetector(MODEL_1, paper_params(theta_hat0=(0.15, 0.01, 0.02, 70.0)))
    motion = single_module_motion(2.0, 1e-3, seed=9)
    for t, qd, ts, tc in zip(*motion.lists(), strict=True):
        flag = det.step(t, qd, ts, tc)
        assert det.e == det.tau_f - det.tau_f_hat  # eq (25)
        assert flag == det.fault == (abs(det.e) > det.threshold)
        assert len(det.theta_hat) == 4 and len(det.Y_f) == 4
    assert det.n_samples == motion.t.size
    assert det.t_elapsed == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("sample", "error"),
    [
        ((1.0, math.nan, 0.0, 0.0), NonFiniteSampleError),
        ((1.0, 0.0, math.inf, 0.0), NonFiniteSampleError),
        ((math.nan, 0.0, 0.0, 0.0), NonFiniteSampleError),
        ((1.0, 0.0, 0.0, -math.inf), NonFiniteSampleError),
        ((1.0, 2e6, 0.0, 0.0), SampleRangeError),
        ((1.0, 0.0, 0.0, 1e300), SampleRangeError),
        ((0.5, 0.0, 0.0, 0.0), SampleOrderError),  # earlier than the previous sample
        ((0.5 + 1e-3, 0.0, 0.0, 0.0), SampleOrderError),  # duplicate time
    ],
)
def test_bad_sample_is_rejected_and_leaves_the_state_unchanged(sample, error) -> None:
    det = FaultDetector(MODEL_1, paper_params())
    det.step(0.0, 0.1, 0.2, 0.01)
    det.step(0.5 + 1e-3, 0.1, 0.2, 0.01)
    before = (det.e, det.tau_f, det.tau_f_hat, det.theta_hat, det.Y_f, det.n_samples, det.t_elapsed)
    with pytest.raises(error):
        det.step(*sample)
    assert (det.e, det.tau_f, det.tau_f_hat, det.theta_hat, det.Y_f, det.n_samples, det.t_elapsed) == before
    det.step(1.0, 0.1, 0.2, 0.01)  # and it goes on
    assert det.n_samples == 3


def test_reset_forgets_everything() -> None:
    p = paper_params(theta_hat0=(0.15, 0.01, 0.02, 70.0))
    det = FaultDetector(MODEL_1, p)
    motion = single_module_motion(1.0, 1e-3, seed=10)
    first = run(det, motion)
    det.reset()
    assert det.theta_hat == p.theta_hat0 and det.n_samples == 0
    second = run(det, motion)
    np.testing.assert_array_equal(first["e"], second["e"])


def test_absurd_settings_cannot_make_the_state_non_finite() -> None:
    # max_abs_input raised to 1e300: qd = 1e200 passes the range check, but the sample is refused
    # rather than turning e and theta_hat into NaN (which would silently stop all detection)
    det = FaultDetector(MODEL_1, paper_params(max_abs_input=1e300))
    det.step(0.0, 0.1, 0.2, 0.01)
    with pytest.raises(DetectorStateError):
        det.step(1e-3, 1e200, 1e200, 1e200)
    assert det.n_samples == 1
    det.step(2e-3, 0.1, 0.2, 0.01)
    assert math.isfinite(det.e) and all(math.isfinite(x) for x in det.theta_hat)
