"""Invariants of the detector over arbitrary input sequences (hypothesis)."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from module_agent.core import FaultDetector
from mrr_contract.errors import SampleError
from tests.helpers import MODEL_1, paper_params

LIMIT = 1e6  # DetectorParams.max_abs_input default
values = st.floats(min_value=-LIMIT, max_value=LIMIT, allow_nan=False, allow_infinity=False)
intervals = st.floats(min_value=1e-9, max_value=100.0, allow_nan=False, allow_infinity=False)
samples = st.lists(st.tuples(intervals, values, values, values), min_size=1, max_size=60)
theta0 = st.tuples(*(st.floats(min_value=-1e3, max_value=1e3) for _ in range(4)))


@given(seq=samples, th=theta0, t_c=st.floats(min_value=0.0, max_value=50.0), fixed=st.booleans())
def test_finite_inputs_give_finite_outputs(seq, th, t_c, fixed) -> None:
    det = FaultDetector(MODEL_1, paper_params(theta_hat0=th, t_c=t_c, threshold="fixed" if fixed else "dead_zone"))
    t = 0.0
    for dt, qd, tau_s, tau_cmd in seq:
        t += dt
        det.step(t, qd, tau_s, tau_cmd)
        outputs = (det.e, det.threshold, det.tau_f, det.tau_f_hat, *det.theta_hat, *det.Y_f)
        assert all(math.isfinite(v) for v in outputs), outputs


@given(seq=samples, t_c=st.floats(min_value=0.0, max_value=500.0))
def test_flag_never_fires_before_t_c(seq, t_c) -> None:
    # eq (53): until t_c the threshold is |e| + epsilon, which |e| cannot exceed
    det = FaultDetector(MODEL_1, paper_params(t_c=t_c))
    t = 0.0
    for dt, qd, tau_s, tau_cmd in seq:
        t += dt
        flag = det.step(t, qd, tau_s, tau_cmd)
        if det.t_elapsed <= t_c:
            assert not flag


@given(
    seq=st.lists(
        st.tuples(
            st.floats(min_value=-10.0, max_value=10.0),
            st.floats(allow_nan=True, allow_infinity=True),
            st.floats(allow_nan=True, allow_infinity=True),
            st.floats(allow_nan=True, allow_infinity=True),
        ),
        max_size=40,
    )
)
def test_any_float_sequence_is_either_accepted_finitely_or_rejected(seq) -> None:
    # time may go backwards, values may be NaN, inf or huge: each sample is accepted (and all outputs
    # stay finite) or raises a SampleError and changes nothing
    det = FaultDetector(MODEL_1, paper_params())
    t = 0.0
    for dt, qd, tau_s, tau_cmd in seq:
        t += dt
        before = (det.n_samples, det.theta_hat, det.e)
        try:
            det.step(t, qd, tau_s, tau_cmd)
        except SampleError:
            assert (det.n_samples, det.theta_hat, det.e) == before
            continue
        assert all(math.isfinite(v) for v in (det.e, det.threshold, *det.theta_hat))
