"""Identification of a module's friction on logs built here: known parameters recovered, what a log cannot tell
refused with the reason, the filter the detector's own, the covariance's correction for coloured residuals.

The logs come from the prescribed-motion generator (sim_bus.prescribed), which satisfies the paper's
motor-side model exactly: module 1 (the base) has no coupling term, so its model is the truth, and any error
beyond the noise's is the identification's.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from module_agent.core import DetectorParams, FaultDetector, ModuleModel
from module_agent.core.identification import (
    PARAMETERS,
    Identification,
    IdentificationSettings,
    ModuleSignals,
    Nominal,
    filter_foh,
    hac_covariance,
    held_input_inertia,
    identify,
    simulate_velocity,
    validate,
    velocity_noise,
)
from mrr_contract.config import load_robot_config
from sim_bus.prescribed import PrescribedMotion, synthesize_robot_log
from sim_bus.trajectory import SineTrajectory

ROBOT = load_robot_config()
M1 = ROBOT.modules[0]
NOMINAL = Nominal(
    M=M1.rotor_inertia * M1.gear_ratio,
    gear_ratio=M1.gear_ratio,
    B=M1.friction.B,
    Fc=M1.friction.Fc,
    Fs=M1.friction.Fs,
    Ftau=M1.friction.Ftau,
    g1=M1.friction.g1,
    g2=M1.friction.g2,
)
TRUE = {k: NOMINAL.value(k) for k in PARAMETERS}
# the prescribed log's command is the model's torque at each instant, not held between samples
SETTINGS = IdentificationSettings(held_command=False)


def module_1(duration: float, seed: int, noise: float = 1e-3, **motion: object) -> ModuleSignals:
    mo = PrescribedMotion(duration=duration, velocity_noise=noise, torque_noise=noise, seed=seed, **motion)  # type: ignore[arg-type]
    log = synthesize_robot_log(ROBOT, mo)
    r = log.module == 1
    return ModuleSignals(log.t[r], log.qd[r], log.tau_s[r], log.tau_cmd[r], source="prescribed")


def started_from(nominal: Nominal, **factors: float) -> Nominal:
    """A robot file off the truth: the identification must move away from it."""
    values = {k: getattr(nominal, k) * factors.get(k, 1.0) for k in ("M", "B", "Fc", "Fs", "Ftau", "g1", "g2")}
    return Nominal(gear_ratio=nominal.gear_ratio, **values)


@pytest.mark.slow
def test_known_parameters_are_recovered_within_their_intervals() -> None:
    """From a file 20-30 % off, 60 s with sensor noise: every parameter back, each within 4 standard errors (a
    95 % interval misses one in 20; 4 in 30 000), and within the issue's accuracies by far."""
    sig = module_1(60.0, seed=3)
    found = identify([sig], started_from(NOMINAL, B=1.25, Fc=0.8, Fs=1.3, Ftau=0.75, M=1.2, g1=1.1, g2=0.9), SETTINGS)
    assert not any(e.refused for e in found.estimates.values())
    for name in PARAMETERS:
        e = found.estimates[name]
        assert abs(e.value - TRUE[name]) < 4.0 * e.std_error, (name, e.value, TRUE[name], e.std_error)
    rel = {name: abs(found.estimates[name].value / TRUE[name] - 1.0) for name in PARAMETERS}
    assert rel["B"] < 0.01 and rel["Fc"] < 0.01 and rel["M"] < 0.02
    assert rel["Fs"] < 0.1 and rel["Ftau"] < 0.2 and rel["G1"] < 0.05
    g = found.load_factors()
    assert g["g1"][0] == pytest.approx(NOMINAL.g1, rel=0.05) and g["g1"][1] > 0.0
    # the estimate is the data's, not the file's: standard errors far below the distance it moved
    assert found.estimates["B"].std_error < 0.01 * abs(NOMINAL.B * 0.25)


@pytest.mark.slow
def test_the_covariance_is_within_a_few_times_the_scatter_over_noise_draws() -> None:
    """Over independent noise draws the estimates scatter about as their standard errors say: within a factor of
    3. Measured over 12 draws of 20 s: 1.6-2.3 times the median standard error (B, Fc, M): the intervals are
    about twice too narrow even on data the model fits exactly (docs/realism.md: not yet explained)."""
    values, errors = [], []
    for seed in range(8):
        found = identify([module_1(20.0, seed=100 + seed, noise=2e-3)], NOMINAL, SETTINGS)
        values.append(found.estimates["B"].value)
        errors.append(found.estimates["B"].std_error)
    scatter = float(np.std(values, ddof=1))
    assert 0.5 < scatter / float(np.median(errors)) < 3.0


def test_least_squares_and_instruments_agree_without_noise() -> None:
    sig = module_1(15.0, seed=1, noise=0.0)
    ls = identify([sig], NOMINAL, IdentificationSettings(held_command=False, instruments=False))
    iv = identify([sig], NOMINAL, SETTINGS)
    for name in ("M", "B", "Fc"):
        assert ls.estimates[name].value == pytest.approx(iv.estimates[name].value, rel=1e-4)
        assert ls.estimates[name].value == pytest.approx(TRUE[name], rel=1e-3)


def test_a_log_that_never_reverses_is_refused_for_coulomb_and_stribeck() -> None:
    """Moving one way only: sgn(qd) is constant, an offset of the sensor would look the same."""
    n = 20001
    t = np.arange(n, dtype=np.float64) * 1e-3
    qd = 1.0 + 0.5 * np.sin(2.0 * t)
    tau_s = 0.1 * np.cos(2.0 * t)
    a = np.abs(tau_s)
    F = (
        NOMINAL.B * qd
        + NOMINAL.Fc * (1 + NOMINAL.g1 * a + NOMINAL.g2 * a * a)
        + NOMINAL.Fs * np.exp(-NOMINAL.Ftau * qd * qd)
    )
    qdd = np.cos(2.0 * t)
    cmd = NOMINAL.M * qdd + F + tau_s / NOMINAL.gear_ratio
    found = identify([ModuleSignals(t, qd, tau_s, cmd)], NOMINAL, SETTINGS)
    for name in ("Fc", "Fs", "Ftau"):
        e = found.estimates[name]
        assert e.refused is not None and "reverses 0 time(s)" in e.refused
        assert e.value == NOMINAL.value(name) and e.std_error == 0.0
    assert found.estimates["B"].refused is None
    assert found.estimates["B"].value == pytest.approx(NOMINAL.B, rel=1e-3)


def test_a_motion_that_never_visits_the_stribeck_velocities_is_refused_for_them() -> None:
    """A fast motion reverses quickly: too few samples below 3 vs for Fs and Ftau (6 rad/s at its peak, once a
    second through 0: the rows within 3 filter time constants of a reversal are left out, the rest must tell Fc)."""
    fast = (SineTrajectory((2.0,), (3.0,), (0.0,)), SineTrajectory((1.0,), (2.5,), (0.0,)))
    sig = module_1(10.0, seed=2, trajectories=fast)
    found = identify([sig], NOMINAL, IdentificationSettings(held_command=False, stribeck_share=0.2))
    for name in ("Fs", "Ftau"):
        reason = found.estimates[name].refused
        assert reason is not None and "Stribeck" in reason
    assert found.estimates["Fc"].refused is None


def test_a_parameter_the_log_does_not_determine_is_refused_as_not_excited() -> None:
    """Noise far above the Stribeck term's effect over a short log: its standard error exceeds the limit."""
    sig = module_1(3.0, seed=5, noise=0.05)
    found = identify([sig], NOMINAL, IdentificationSettings(held_command=False, max_relative_error=0.02))
    refused = {k: e.refused for k, e in found.estimates.items() if e.refused}
    assert refused and any("not excited enough" in r or "collinear" in r for r in refused.values())
    assert all(found.estimates[k].value == NOMINAL.value(k) for k in refused)


def test_a_short_log_is_an_error_naming_what_it_needs() -> None:
    sig = module_1(0.3, seed=1)
    with pytest.raises(ValueError, match="longer than"):
        identify([sig], NOMINAL, SETTINGS)


def test_a_log_that_reverses_all_the_time_is_an_error_naming_why() -> None:
    # through zero velocity every 0.2 s: no row is 0.3 s past a reversal
    shaking = (SineTrajectory((0.1,), (15.0,), (0.0,)), SineTrajectory((0.1,), (15.0,), (0.0,)))
    sig = module_1(5.0, seed=1, trajectories=shaking)
    with pytest.raises(ValueError, match="away from standstill and reversals"):
        identify([sig], NOMINAL, SETTINGS)


def test_the_filter_is_the_detectors_own() -> None:
    """filter_foh's tau_f and f * qd are the detector's tau_f and Y_f[0] (its first-order hold, y_0 = 0)."""
    sig = module_1(2.0, seed=4)
    rng = np.random.default_rng(0)
    t = sig.t + np.concatenate([[0.0], rng.uniform(-2e-4, 2e-4, sig.t.size - 1)])  # uneven stamps
    det = FaultDetector(
        ModuleModel(M1.rotor_inertia, M1.gear_ratio, M1.friction.g1, M1.friction.g2), DetectorParams(M1.friction.theta)
    )
    tau_f, qf = [], []
    for k in range(t.size):
        det.step(float(t[k]), float(sig.qd[k]), float(sig.tau_s[k]), float(sig.tau_cmd[k]))
        tau_f.append(det.tau_f)
        qf.append(det.Y_f[0])
    got = filter_foh(t, np.column_stack([sig.tau_cmd, sig.qd]), 1.0, 10.0)
    np.testing.assert_allclose(got[:, 0], tau_f, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(got[:, 1], qf, rtol=1e-10, atol=1e-14)


def test_a_held_input_is_filtered_as_held() -> None:
    """A step held from t_0: the filter's response is exactly (alpha / beta) (1 - exp(-beta t))."""
    t = np.linspace(0.0, 1.0, 101)
    u = np.ones_like(t)
    got = filter_foh(t, u, 1.0, 10.0, hold=True)
    np.testing.assert_allclose(got, 0.1 * (1.0 - np.exp(-10.0 * t)), rtol=1e-12, atol=1e-15)


def test_newey_west_counts_the_correlation_that_a_white_noise_formula_misses() -> None:
    """An AR(1) of pole 0.95 and unit innovations: the variance of its sum over n samples is n / (1 - rho)^2,
    39 times the white-noise formula's n / (1 - rho^2)."""
    rng = np.random.default_rng(1)
    rho, n, reps = 0.95, 20000, 20
    estimates = []
    for _ in range(reps):
        e = rng.standard_normal(n)
        x = np.empty(n)
        x[0] = e[0] / math.sqrt(1.0 - rho * rho)
        for k in range(1, n):
            x[k] = rho * x[k - 1] + e[k]
        S, lags = hac_covariance([x[:, None]])
        estimates.append(S[0, 0])
    truth = n / (1.0 - rho) ** 2
    assert lags > 20
    # Bartlett's kernel is biased low by about sum |l| gamma_l / L: a few per cent at Andrews' bandwidth
    assert 0.8 < float(np.median(estimates)) / truth < 1.1
    assert truth / (n / (1.0 - rho * rho)) == pytest.approx(39.0)


def test_the_models_own_velocity_follows_the_motion() -> None:
    """With the true parameters, the motor-side model driven by the recorded command and load follows qd."""
    sig = module_1(5.0, seed=1, noise=0.0)
    v = simulate_velocity(sig, TRUE, NOMINAL)
    assert np.sqrt(np.mean((v - sig.qd) ** 2)) < 0.02 * np.sqrt(np.mean(sig.qd**2))


def test_the_velocity_noise_is_read_off_the_log() -> None:
    sig = module_1(5.0, seed=1, noise=2e-3)
    assert velocity_noise(sig.qd) == pytest.approx(2e-3, rel=0.1)


@pytest.mark.slow
def test_validation_on_a_held_out_log_reports_its_residual() -> None:
    found = identify([module_1(30.0, seed=8)], NOMINAL, SETTINGS)
    held = validate([module_1(20.0, seed=9)], NOMINAL, found)
    assert held.samples > 15000 and held.rms > 0.0
    assert held.p99 <= held.p999 <= held.max_abs
    # in the model's class the validation residual is filtered sensor noise: its correlation time is the filter's
    assert 0.5 < held.iat_ratio < 2.0
    assert held.structural == held.p999
    assert math.isfinite(held.fit_rms)


def load_near_zero(seed: int, sigma: float = 2e-3) -> ModuleSignals:
    """30 s of module 1's model exactly (eq (1)-(6), no filter, no plant) with a load of 4 mNm around 0: the torque
    sensor's noise (``sigma``) is then as large as the load, so ``|tau_s|`` in eq (6) is mostly the noise's."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 30.0, 1e-3)
    w1, w2 = 2.0 * math.pi * 0.5, 2.0 * math.pi * 1.3
    v = np.sin(w1 * t) + 0.5 * np.sin(w2 * t + 1.0)
    a = w1 * np.cos(w1 * t) + 0.5 * w2 * np.cos(w2 * t + 1.0)
    tau = 0.004 * np.sin(2.0 * math.pi * 0.7 * t)
    n, sg = NOMINAL, np.sign(v)
    friction = n.B * v + (n.Fc + n.G1 * np.abs(tau) + n.G2 * tau**2) * sg + n.Fs * np.exp(-n.Ftau * v * v) * sg
    cmd = n.M * a + friction + tau / n.gear_ratio
    return ModuleSignals(t, v + 1e-4 * rng.standard_normal(t.size), tau + sigma * rng.standard_normal(t.size), cmd)


@pytest.mark.slow
def test_simex_takes_the_torque_sensors_noise_out_of_the_load_terms() -> None:
    """The friction follows the true load, the columns the measured one: ``|tau + n|`` exceeds ``|tau|`` by up to
    0.8 sigma, along Fc's own column. Without the correction Fc reads 0.6 % low and G1 34 % high, 15 and 14 standard
    errors off (measured: seeds 0-2 gave 15-22); SIMEX brings both within 1.2 (seeds 0-2), so 3 holds with room.
    Re-solving Ftau in SIMEX moves it towards the truth, which holding it does not (z -0.11 -> -0.01 here;
    seeds 1, 2: -1.07 -> -0.90, -1.42 -> -1.33)."""
    sig = load_near_zero(seed=0)
    naive = identify([sig], NOMINAL, IdentificationSettings(held_command=False, simex_replicates=0))
    corrected = identify([sig], NOMINAL, SETTINGS)
    ftau_held = identify([sig], NOMINAL, replace(SETTINGS, simex_ftau=False))

    def z(found: Identification, name: str) -> float:
        e = found.estimates[name]
        return float((e.value - TRUE[name]) / e.std_error)

    assert z(naive, "Fc") < -8.0 and z(naive, "G1") > 8.0
    assert abs(z(corrected, "Fc")) < 3.0 and abs(z(corrected, "G1")) < 3.0
    # the rest as without it: B within 1.5, M 1.4-3.5 standard errors low either way (seeds 0-2; -0.05 %)
    assert abs(z(corrected, "B")) < 3.0 and abs(z(corrected, "M")) < 5.0
    assert abs(z(corrected, "Ftau")) < abs(z(ftau_held, "Ftau")) - 0.05


def held_command_log(duration: float = 20.0, dt: float = 1e-3, substeps: int = 10) -> ModuleSignals:
    """Module 1's model driven by a command held over each 1 ms sample (what a drive does), its velocity
    integrated between samples (exactly for ``M qd' = u - B qd``, the rest held over each 0.1 ms sub-step); no
    noise. The command is the model's torque along a smooth motion plus a little velocity feedback."""
    n = NOMINAL
    t = np.arange(round(duration / dt), dtype=np.float64) * dt
    w = [2.0 * math.pi * f for f in (0.3, 0.7, 1.1, 2.3)]
    vd = 1.2 * np.sin(w[0] * t) + 0.6 * np.sin(w[1] * t + 1.0) + 0.3 * np.sin(w[3] * t + 2.0)
    ad = 1.2 * w[0] * np.cos(w[0] * t) + 0.6 * w[1] * np.cos(w[1] * t + 1.0) + 0.3 * w[3] * np.cos(w[3] * t + 2.0)

    def rest(v: float, tau: float) -> float:
        """Everything but M qd' and B qd: eq (4)-(6)'s Coulomb, load and Stribeck parts, and the sensor's share."""
        s = math.copysign(1.0, v)
        load = n.Fc + n.G1 * abs(tau) + n.G2 * tau * tau
        return load * s + n.Fs * math.exp(-n.Ftau * v * v) * s + tau / n.gear_ratio

    h = dt / substeps
    decay = math.exp(-n.B * h / n.M)
    v = float(vd[0])
    qd, tau_s, cmd = np.empty(t.size), 0.3 * np.sin(w[2] * t + 0.5), np.empty(t.size)
    for k in range(t.size):
        qd[k] = v
        cmd[k] = n.M * ad[k] + n.B * vd[k] + rest(float(vd[k]), float(tau_s[k])) + 0.05 * (vd[k] - v)
        for j in range(substeps):
            tau = 0.3 * math.sin(w[2] * (t[k] + (j + 0.5) * h) + 0.5)
            # M qd' = (u - rest) - B qd, exact over the sub-step with the rest held
            v_end = (cmd[k] - rest(v, tau)) / n.B
            v = v_end + (v - v_end) * decay
    return ModuleSignals(t.astype(np.float64), qd, tau_s, cmd)


def test_a_held_command_reads_as_inertia_unless_corrected() -> None:
    """Within a held sample the velocity curves (``qd'' = -(B/M) qd'``), which the model's straight line between
    samples misses: the fit's M is ``B^2 h^2 / (12 M)`` high, 0.042 % here. Reported corrected, M is within
    0.02 % (measured: -0.010 %, the same at 40 sub-steps: the held rest's own share), the fit's 0.03 % off."""
    found = identify([held_command_log()], NOMINAL, IdentificationSettings(slow_velocity=0.01, simex_replicates=0))
    M = found.estimates["M"].value
    B = found.estimates["B"].value
    fit = M + B * B * 1e-6 / (12.0 * M)  # the fit's own, to first order
    assert held_input_inertia(fit, B, 1e-3) == pytest.approx(M, rel=1e-6)
    assert abs(M / TRUE["M"] - 1.0) < 2e-4
    assert fit / TRUE["M"] - 1.0 > 2.5e-4
