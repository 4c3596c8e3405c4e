"""The batch form steps N detectors exactly as N per-sample detectors do (to 1e-12)."""

from __future__ import annotations

import numpy as np
import pytest

from module_agent.core import BatchFaultDetector, DetectorParams, FaultDetector, ModuleModel
from mrr_contract.errors import DetectorStateError, NonFiniteSampleError, SampleOrderError
from tests.helpers import THETA_1, single_module_motion

GENERAL_GAMMA = (
    (3.5, 0.4, 0.0, 0.1),
    (0.4, 2.0, 0.2, 0.0),
    (0.0, 0.2, 2.25, 0.3),
    (0.1, 0.0, 0.3, 3.0),
)


def detectors(n: int, rng: np.random.Generator, general_gamma: bool) -> tuple[list[ModuleModel], list[DetectorParams]]:
    models, params = [], []
    for i in range(n):
        models.append(
            ModuleModel(
                rotor_inertia=rng.uniform(1e-5, 3e-5),
                gear_ratio=rng.choice([50.0, 101.0, 160.0]),
                g1=rng.uniform(0, 6),
                g2=rng.uniform(0, 1),
            )
        )
        theta0 = tuple(np.asarray(THETA_1) * rng.uniform(0.6, 1.4, 4))
        params.append(
            DetectorParams(
                theta_hat0=theta0,
                beta=rng.uniform(5.0, 20.0),
                alpha=rng.uniform(0.5, 2.0),
                # a small M0 on some detectors exercises the sigma-modification branch of eq (34)
                M0=50.0 if i % 3 == 0 else 150.0,
                t_c=rng.uniform(0.0, 2.0),
                rho_c=rng.uniform(1e-3, 1e-2),
                threshold="fixed" if i % 4 == 1 else "dead_zone",
                Gamma=GENERAL_GAMMA if general_gamma and i % 2 == 0 else DetectorParams((0.0, 0.0, 0.0, 0.0)).Gamma,
                # the baselines in the same batch: no adaptation on some, eq (30)'s bound on others
                adaptation=i % 5 != 2,
                uncertainty=0.3 if i % 3 == 2 else 0.0,
                # an identification's half-widths and structural term on one
                uncertainty_abs=(3e-3, 4e-4, 2e-3, 5.0) if i == 4 else None,
                bound_offset=2e-4 if i == 4 else 0.0,
            )
        )
    return models, params


@pytest.mark.parametrize("general_gamma", [False, True])
def test_batch_agrees_with_per_sample_steps(general_gamma: bool) -> None:
    rng = np.random.default_rng(2024)
    n, duration = 7, 4.0
    models, params = detectors(n, rng, general_gamma)
    # each detector its own motion and its own uneven timestamps, with some very short intervals
    # (beta h below the series switch of the hold coefficients) mixed with long ones
    motions = [single_module_motion(duration, 1e-3, jitter=0.95, seed=100 + i) for i in range(n)]
    T = min(m.t.size for m in motions)
    cols = [np.column_stack([getattr(m, name)[:T] for m in motions]) for name in ("t", "qd", "tau_s", "tau_cmd")]
    cols[0][5, 2] = cols[0][4, 2] + 1e-6
    batch = BatchFaultDetector(models, params).run(
        *cols, outputs=("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat", "bound")
    )

    for i in range(n):
        det = FaultDetector(models[i], params[i])
        for k in range(T):
            flag = det.step(*(float(c[k, i]) for c in cols))
            assert batch["fault"][k, i] == flag
            # 1e-12 absolute on torques of ~1e-2 Nm and on theta entries of up to ~140 (measured: ~1e-17;
            # the two forms add in the same order, so only libm's and numpy's exp differ, by an ulp)
            assert abs(batch["e"][k, i] - det.e) <= 1e-12
            assert abs(batch["tau_f"][k, i] - det.tau_f) <= 1e-12
            assert abs(batch["tau_f_hat"][k, i] - det.tau_f_hat) <= 1e-12
            assert abs(batch["threshold"][k, i] - det.threshold) <= 1e-12
            assert abs(batch["bound"][k, i] - det.bound) <= 1e-12
            np.testing.assert_allclose(batch["theta_hat"][k, i], det.theta_hat, rtol=0.0, atol=1e-12)


def test_sigma_branch_was_exercised() -> None:
    rng = np.random.default_rng(1)
    models, params = detectors(3, rng, False)
    b = BatchFaultDetector(models, params)
    m = single_module_motion(0.2, 1e-3, seed=1)
    for k in range(m.t.size):
        b.step(np.full(3, m.t[k]), np.full(3, m.qd[k]), np.full(3, m.tau_s[k]), np.full(3, m.tau_cmd[k]))
    assert b.sigma_s[0] > 0.0  # M0 = 50 < |theta_hat| ~ 100 on detector 0


def test_bad_batch_sample_changes_no_detector() -> None:
    rng = np.random.default_rng(3)
    models, params = detectors(3, rng, False)
    b = BatchFaultDetector(models, params)
    b.step([0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    b.step([0.1, 0.1, 0.1], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    theta, e = b.theta_hat, b.e.copy()
    for bad in ([0.1, np.nan, 0.3], [0.0, 0.0, np.inf], [0.01, np.nan, 0.01]):
        with pytest.raises(NonFiniteSampleError):
            b.step([0.2, 0.2, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], bad)
        with pytest.raises(NonFiniteSampleError):
            b.step([0.2, 0.2, 0.2], bad, [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    with pytest.raises(SampleOrderError, match="detector 1"):
        b.step([0.2, 0.1, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    np.testing.assert_array_equal(b.theta_hat, theta)
    np.testing.assert_array_equal(b.e, e)


def test_shape_mismatch_is_named() -> None:
    rng = np.random.default_rng(4)
    b = BatchFaultDetector(*detectors(2, rng, False))
    with pytest.raises(ValueError, match="qd has shape"):
        b.step([0.0, 0.0], [0.0], [0.0, 0.0], [0.0, 0.0])


def test_near_even_timestamps_share_coefficients_as_the_per_sample_form_does() -> None:
    # the hold coefficients are cached per detector while the interval stays within 1e-9 relative;
    # here one detector has timestamps with representation noise (t ~ 1000 s, +-4e-13 s), the other
    # real jitter, and large torques: both forms must still agree
    rng = np.random.default_rng(7)
    T = 3000
    t_even = 1000.0 + np.arange(T) * 1e-3 + rng.uniform(-4e-13, 4e-13, T)
    t_jit = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, T))
    t = np.column_stack([t_even, t_jit])
    qd = np.column_stack([np.sin(np.arange(T) * 1e-3 * 3.0), np.cos(np.arange(T) * 1e-3 * 2.0)])
    tau_s = 5.0 * np.ones((T, 2))
    tau_cmd = 10.0 * np.sin(np.arange(T)[:, None] * 1e-3 * np.array([1.0, 1.7]))
    models, params = detectors(2, rng, False)
    out = BatchFaultDetector(models, params).run(t, qd, tau_s, tau_cmd)
    for i in range(2):
        det = FaultDetector(models[i], params[i])
        for k in range(T):
            det.step(float(t[k, i]), float(qd[k, i]), float(tau_s[k, i]), float(tau_cmd[k, i]))
            assert abs(out["e"][k, i] - det.e) <= 1e-12 * max(1.0, abs(det.e))


def test_batch_reset_starts_over() -> None:
    rng = np.random.default_rng(8)
    models, params = detectors(3, rng, True)
    m = single_module_motion(1.0, 1e-3, seed=2)
    cols = [np.column_stack([getattr(m, name)] * 3) for name in ("t", "qd", "tau_s", "tau_cmd")]
    b = BatchFaultDetector(models, params)
    first = b.run(*cols)
    b.reset()
    second = b.run(*cols)
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])


def test_a_step_that_would_go_non_finite_is_refused_by_both_forms() -> None:
    # settings that allow absurd magnitudes: qd = 1e200 passes the range check but overflows qd^2
    params = DetectorParams(theta_hat0=THETA_1, max_abs_input=1e300)
    model = ModuleModel(rotor_inertia=1.68e-5, gear_ratio=101.0, g1=4.9, g2=0.6)
    det = FaultDetector(model, params)
    det.step(0.0, 0.1, 0.0, 0.0)
    with pytest.raises(DetectorStateError):
        det.step(1e-3, 1e200, 1e200, 0.0)
    assert det.n_samples == 1 and all(np.isfinite(det.theta_hat))
    b = BatchFaultDetector([model, model], params)
    b.step([0.0, 0.0], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0])
    with pytest.raises(DetectorStateError, match="detector 1"):
        b.step([1e-3, 1e-3], [0.1, 1e200], [0.0, 1e200], [0.0, 0.0])
    assert np.isfinite(b.theta_hat).all() and b.n_samples == 1
    b.step([1e-3, 1e-3], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0])  # and it goes on
