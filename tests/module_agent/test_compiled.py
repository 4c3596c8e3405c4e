"""The compiled kernels (numba, the default path) step detectors exactly as the pure forms do (to 1e-12).

Skipped where numba is not installed; ``./run test`` installs it (the dev extra includes the fast one).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from module_agent import compiled
from module_agent.compiled import OUT_COLUMNS, CompiledBatchFaultDetector, run_detector_arrays
from module_agent.core import BatchFaultDetector, DetectorParams, FaultDetector, ModuleModel
from mrr_contract.errors import (
    DetectorStateError,
    NonFiniteSampleError,
    SampleError,
    SampleOrderError,
    SampleRangeError,
)
from tests.helpers import MODEL_1, THETA_1, single_module_motion
from tests.module_agent.core.test_batch import GENERAL_GAMMA, detectors

pytest.importorskip("numba")

# the pure form's values after each step, in OUT_COLUMNS order
_PURE = ("e", "threshold", "fault", "tau_f", "tau_f_hat")
# 1e-12 absolute on torques of 1e-3..10 Nm and theta entries up to ~150, relative on larger ones: both forms add
# in the same order with IEEE doubles (measured: bit for bit here; only libm's exp could differ, by an ulp)
TOL = 1e-12


def pure_rows(det: FaultDetector, t, qd, tau_s, tau_cmd) -> np.ndarray:
    out = np.empty((len(t), len(OUT_COLUMNS)))
    for k in range(len(t)):
        det.step(float(t[k]), float(qd[k]), float(tau_s[k]), float(tau_cmd[k]))
        out[k, :5] = [float(getattr(det, name)) for name in _PURE]
        out[k, 5:9] = det.theta_hat
        out[k, 9] = det.bound
    return out


def assert_close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL)


def params_for(case: str) -> DetectorParams:
    theta0 = tuple(x * k for x, k in zip(THETA_1, (1.3, 0.7, 1.3, 0.7), strict=True))
    base: dict[str, object] = {"theta_hat0": theta0, "t_c": 1.0, "rho_c": 5e-3}
    extra: dict[str, dict[str, object]] = {
        "paper": {},
        "general_gamma": {"Gamma": GENERAL_GAMMA},
        "leakage": {"M0": 50.0},  # |theta_hat| ~ 100 > M0: eq (34)'s sigma-modification acts
        "leakage_general_gamma": {"M0": 50.0, "Gamma": GENERAL_GAMMA},
        "fixed_model": {"adaptation": False},
        "bounded": {"uncertainty": 0.3},
        # an identification's bound: each parameter's own half-width and a structural term
        "bounded_identified": {"uncertainty_abs": (3e-3, 4e-4, 2e-3, 5.0), "bound_offset": 2e-4, "adaptation": False},
        "fixed_threshold": {"threshold": "fixed"},
    }
    return DetectorParams(**(base | extra[case]))  # type: ignore[arg-type]


CASES = [
    "paper", "general_gamma", "leakage", "leakage_general_gamma", "fixed_model", "bounded", "bounded_identified",
    "fixed_threshold",
]  # fmt: skip


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("jitter", [0.0, 0.95])
def test_one_module_agrees_with_the_per_sample_form(case: str, jitter: float) -> None:
    m = single_module_motion(3.0, 1e-3, jitter=jitter, seed=11)
    t = m.t.copy()
    if jitter:
        t[100] = t[99] + 1e-7  # beta h below the hold coefficients' series switch
    p = params_for(case)
    fast, pure = FaultDetector(MODEL_1, p), FaultDetector(MODEL_1, p)
    got = run_detector_arrays(fast, t, m.qd, m.tau_s, m.tau_cmd)
    assert got is not None
    out, taken = got
    assert taken == t.size
    assert_close(out.T, pure_rows(pure, t, m.qd, m.tau_s, m.tau_cmd))
    # the detector object carries on where the kernel stopped, as if it had stepped itself
    fs, ps = fast.snapshot(), pure.snapshot()
    assert fs.keys() == ps.keys()
    for key in fs:
        assert_close(np.asarray(fs[key], dtype=float), np.asarray(ps[key], dtype=float))
    fast.step(t[-1] + 1e-3, 0.1, 0.2, 0.01)
    pure.step(t[-1] + 1e-3, 0.1, 0.2, 0.01)
    assert abs(fast.e - pure.e) <= TOL


def test_the_leakage_branch_ran() -> None:
    m = single_module_motion(0.5, 1e-3, seed=1)
    det = FaultDetector(MODEL_1, params_for("leakage"))
    run_detector_arrays(det, m.t, m.qd, m.tau_s, m.tau_cmd)
    assert det.sigma_s > 0.0


@pytest.mark.parametrize(
    ("where", "value", "error"),
    [
        ("qd", math.nan, NonFiniteSampleError),
        ("tau_s", math.inf, NonFiniteSampleError),
        ("t", math.nan, NonFiniteSampleError),
        ("tau_cmd", 2e6, SampleRangeError),
        ("t", "repeat", SampleOrderError),
        ("t", "back", SampleOrderError),
    ],
)
def test_a_refused_sample_stops_the_kernel_where_the_pure_form_raises(where: str, value: object, error: type) -> None:
    m = single_module_motion(0.5, 1e-3, seed=3)
    cols = {"t": m.t.copy(), "qd": m.qd.copy(), "tau_s": m.tau_s.copy(), "tau_cmd": m.tau_cmd.copy()}
    k = 200
    if value == "repeat":
        cols["t"][k] = cols["t"][k - 1]
    elif value == "back":
        cols["t"][k] = cols["t"][k - 1] - 1e-3
    else:
        cols[where][k] = value
    fast, pure = FaultDetector(MODEL_1, params_for("paper")), FaultDetector(MODEL_1, params_for("paper"))
    got = run_detector_arrays(fast, cols["t"], cols["qd"], cols["tau_s"], cols["tau_cmd"])
    assert got is not None and got[1] == k
    ref = pure_rows(pure, *(cols[n][:k] for n in ("t", "qd", "tau_s", "tau_cmd")))
    assert_close(got[0][:, :k].T, ref)
    sample = tuple(float(cols[n][k]) for n in ("t", "qd", "tau_s", "tau_cmd"))
    with pytest.raises(error) as from_pure:
        pure.step(*sample)
    with pytest.raises(error) as from_fast:
        fast.step(*sample)
    assert str(from_fast.value) == str(from_pure.value)


def test_a_sample_that_would_break_the_state_is_refused_as_by_the_pure_form() -> None:
    # max_abs_input allows absurd magnitudes: qd = 1e200 passes the range check but overflows qd^2
    p = DetectorParams(theta_hat0=THETA_1, max_abs_input=1e300)
    t, qd, tau_s = np.array([0.0, 1e-3, 2e-3]), np.array([0.1, 0.1, 1e200]), np.array([0.0, 0.0, 1e200])
    fast = FaultDetector(MODEL_1, p)
    got = run_detector_arrays(fast, t, qd, tau_s, np.zeros(3))
    assert got is not None and got[1] == 2 and fast.n_samples == 2
    with pytest.raises(DetectorStateError):
        fast.step(2e-3, 1e200, 1e200, 0.0)


def test_other_detectors_and_the_python_engine_get_none(monkeypatch: pytest.MonkeyPatch) -> None:
    from module_agent.core import AccelerationDetector

    m = single_module_motion(0.1, 1e-3)
    other = AccelerationDetector(MODEL_1, params_for("paper"))
    assert run_detector_arrays(other, m.t, m.qd, m.tau_s, m.tau_cmd) is None
    monkeypatch.setenv("MRR_ENGINE", "python")
    assert compiled.engine() == "python"
    assert run_detector_arrays(FaultDetector(MODEL_1, params_for("paper")), m.t, m.qd, m.tau_s, m.tau_cmd) is None
    assert isinstance(compiled.batch_detector([MODEL_1], params_for("paper")), BatchFaultDetector)
    monkeypatch.delenv("MRR_ENGINE")
    assert compiled.engine() == "compiled"
    assert isinstance(compiled.batch_detector([MODEL_1], params_for("paper")), CompiledBatchFaultDetector)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(0.01, 30.0),
    h=st.floats(1e-5, 0.05),
    case=st.sampled_from(CASES),
)
def test_compiled_equals_pure_on_any_motion(seed: int, scale: float, h: float, case: str) -> None:
    rng = np.random.default_rng(seed)
    T = 300
    t = np.cumsum(rng.uniform(0.2 * h, 1.8 * h, T))
    qd = scale * rng.standard_normal(T)
    qd[rng.random(T) < 0.1] = 0.0  # sat(0) = 0
    tau_s, tau_cmd = scale * rng.standard_normal(T), scale * rng.standard_normal(T)
    p = params_for(case)
    fast = FaultDetector(MODEL_1, p)
    got = run_detector_arrays(fast, t, qd, tau_s, tau_cmd)
    assert got is not None
    out, taken = got
    pure = FaultDetector(MODEL_1, p)
    try:
        ref = pure_rows(pure, t, qd, tau_s, tau_cmd)
    except SampleError:
        assert taken == pure.n_samples  # refused at the same sample
        return
    assert taken == T
    np.testing.assert_allclose(out.T, ref, rtol=TOL, atol=TOL * max(1.0, scale * scale))


# --- the batch form


@pytest.mark.parametrize("general_gamma", [False, True])
def test_compiled_batch_agrees_with_the_batch_form(general_gamma: bool) -> None:
    rng = np.random.default_rng(2024)
    n = 9
    models, params = detectors(n, rng, general_gamma)
    motions = [single_module_motion(2.0, 1e-3, jitter=0.95, seed=100 + i) for i in range(n)]
    T = min(m.t.size for m in motions)
    cols = [np.column_stack([getattr(m, name)[:T] for m in motions]) for name in ("t", "qd", "tau_s", "tau_cmd")]
    names = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat", "bound")
    want = BatchFaultDetector(models, params).run(*cols, outputs=names)
    got = CompiledBatchFaultDetector(models, params).run(*cols, outputs=names)
    for name in names:
        assert got[name].shape == want[name].shape
        assert_close(got[name], want[name])
    # and step by step, with every attribute
    fast, slow = CompiledBatchFaultDetector(models, params), BatchFaultDetector(models, params)
    for k in range(50):
        row = [c[k] for c in cols]
        np.testing.assert_array_equal(fast.step(*row), slow.step(*row))
        for name in ("e", "threshold", "fault", "tau_f", "tau_f_hat", "bound", "sigma_s", "t_elapsed"):
            assert_close(np.asarray(getattr(fast, name), float), np.asarray(getattr(slow, name), float))
        assert_close(fast.theta_hat, slow.theta_hat)
        assert_close(fast.Y_f, slow.Y_f)
    assert fast.n_samples == slow.n_samples == 50


def test_compiled_batch_refuses_as_the_batch_form_and_changes_nothing() -> None:
    rng = np.random.default_rng(3)
    models, params = detectors(3, rng, False)
    b = CompiledBatchFaultDetector(models, params)
    b.step([0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    b.step([0.1, 0.1, 0.1], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    theta, e = b.theta_hat, b.e
    for bad in ([0.1, np.nan, 0.3], [0.0, 0.0, np.inf]):
        with pytest.raises(NonFiniteSampleError):
            b.step([0.2, 0.2, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], bad)
    # a range refusal on one detector and a non-finite value on another: the non-finite one is named, as in the batch
    with pytest.raises(NonFiniteSampleError):
        b.step([0.2, 0.2, 0.2], [1e7, 0.2, np.nan], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    with pytest.raises(SampleRangeError):
        b.step([0.2, 0.2, 0.2], [1e7, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    with pytest.raises(SampleOrderError, match="detector 1"):
        b.step([0.2, 0.1, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    with pytest.raises(ValueError, match="qd has shape"):
        b.step([0.2, 0.2, 0.2], [0.1], [0.0, 0.0, 0.0], [0.01, 0.01, 0.01])
    np.testing.assert_array_equal(b.theta_hat, theta)
    np.testing.assert_array_equal(b.e, e)
    assert b.n_samples == 2


def test_compiled_batch_run_stops_at_the_refused_step_with_every_detector_there() -> None:
    rng = np.random.default_rng(5)
    models, params = detectors(4, rng, True)
    m = single_module_motion(0.5, 1e-3, seed=4)
    cols = [np.column_stack([getattr(m, name)] * 4) for name in ("t", "qd", "tau_s", "tau_cmd")]
    cols[1][300, 2] = np.nan
    fast = CompiledBatchFaultDetector(models, params)
    with pytest.raises(NonFiniteSampleError):
        fast.run(*cols)
    assert fast.n_samples == 300
    slow = BatchFaultDetector(models, params)
    slow.run(*(c[:300] for c in cols))
    assert_close(fast.theta_hat, slow.theta_hat)
    assert_close(fast.e, slow.e)
    # and a state refusal, on the detector that would overflow
    p = DetectorParams(theta_hat0=THETA_1, max_abs_input=1e300)
    model = ModuleModel(rotor_inertia=1.68e-5, gear_ratio=101.0, g1=4.9, g2=0.6)
    b = CompiledBatchFaultDetector([model, model], p)
    with pytest.raises(DetectorStateError, match="detector 1"):
        b.run([[0.0, 0.0], [1e-3, 1e-3]], [[0.1, 0.1], [0.1, 1e200]], [[0.0, 0.0], [0.0, 1e200]], [[0.0, 0.0]] * 2)
    assert b.n_samples == 1 and np.isfinite(b.theta_hat).all()
    b.step([1e-3, 1e-3], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0])  # and it goes on


def test_compiled_batch_reset_and_bad_outputs() -> None:
    rng = np.random.default_rng(8)
    models, params = detectors(3, rng, True)
    m = single_module_motion(0.3, 1e-3, seed=2)
    cols = [np.column_stack([getattr(m, name)] * 3) for name in ("t", "qd", "tau_s", "tau_cmd")]
    b = CompiledBatchFaultDetector(models, params)
    first = b.run(*cols)
    b.reset()
    second = b.run(*cols)
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])
    with pytest.raises(ValueError, match="unknown output"):
        b.run(*cols, outputs=("e", "nope"))
    with pytest.raises(ValueError, match="shape"):
        b.run(cols[0][:, :2], *cols[1:])


# ---------------------------------------------------------------- identification's loops
def test_the_compiled_identification_loops_are_the_numpy_forms() -> None:
    from module_agent.core import identification as ident
    from tests.module_agent.core.test_identification import NOMINAL, SETTINGS, TRUE, module_1

    kernels = compiled.identification_kernels()
    assert kernels is not None
    sig = module_1(5.0, seed=3)
    rng = np.random.default_rng(4)
    # an uneven clock (a log's), a few columns: the blocked cumulative sum against the recursion
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 4001))
    C = rng.normal(0.0, 1.0, (4000, 3))
    want = ident.foh_recurrence(t, C, 10.0)
    np.testing.assert_allclose(kernels.recurrence(t, C, 10.0), want, rtol=0, atol=1e-12 * np.abs(want).max())
    # the model's own velocity, stiction and all (its stops are exact comparisons: the same in both)
    for theta in (TRUE, {**TRUE, "Fs": 3.0 * TRUE["Fs"]}):
        with ident.kernels_in_use(kernels):
            got = ident.simulate_velocity(sig, theta, NOMINAL)
        want_v = ident.simulate_velocity(sig, theta, NOMINAL)
        np.testing.assert_allclose(got, want_v, rtol=0, atol=1e-12 * np.abs(want_v).max())
    # a whole identification: the same estimates, to rounding
    with ident.kernels_in_use(kernels):
        fast = ident.identify([sig], NOMINAL, SETTINGS)
    slow = ident.identify([sig], NOMINAL, SETTINGS)
    for name, est in slow.theta().items():
        assert fast.theta()[name] == pytest.approx(est, rel=1e-7, abs=1e-12), name
    # and the block sets back what was in use before it
    assert ident._KERNELS == ident.IdentificationKernels()


def test_the_python_engine_has_no_compiled_identification(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MRR_ENGINE", "python")
    assert compiled.identification_kernels() is None
