"""Friction model eq (4)-(6), its scalar and array forms, and the detector's linearization eq (7)-(11)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from module_agent.core import regressor
from mrr_contract.friction import friction, friction_torque, load_factor, sat

THETA = np.array([0.12, 0.015, 0.0152, 100.0])
G1, G2 = 4.9, 0.6


def test_sat_is_eq_5() -> None:
    assert [sat(x) for x in (-2.0, 0.0, 3.0)] == [-1.0, 0.0, 1.0]


@pytest.mark.parametrize(("tau_s", "g"), [(0.0, 1.0), (1.0, 1 + 4.9 + 0.6), (-3.0, 1 + 14.7 + 5.4)])
def test_load_factor_is_eq_6(tau_s: float, g: float) -> None:
    assert load_factor(tau_s, G1, G2) == pytest.approx(g)


def test_friction_eq_4_by_hand() -> None:
    qd, tau_s = 0.2, -0.5
    g = 1 + G1 * 0.5 + G2 * 0.25
    want = 0.12 * 0.2 + (g * 0.015 + 0.0152 * np.exp(-100 * 0.04)) * 1.0
    assert friction_torque(qd, tau_s, THETA, G1, G2) == pytest.approx(want, rel=1e-14)
    assert friction_torque(0.0, tau_s, THETA, G1, G2) == 0.0


def test_linearization_is_exact_at_the_nominal_point() -> None:
    # eq (10): F = Y theta + Phi sat(qd), exact when linearized at the true theta
    qd = np.linspace(-2, 2, 401)
    tau_s = 0.7 * np.sin(3 * qd)
    Y, Phi = regressor(qd, tau_s, THETA, G1, G2)
    assert Y.shape == (4, qd.size)
    F_lin = np.einsum("kn,k->n", Y, THETA) + Phi * np.sign(qd)
    np.testing.assert_allclose(F_lin, friction_torque(qd, tau_s, THETA, G1, G2), rtol=1e-13, atol=1e-16)


def test_linearization_error_is_second_order_in_Ftau() -> None:
    # eq (7)-(8) expand exp(-Ftau qd^2) to first order in Ftau around the nominal value
    qd = np.linspace(0.01, 0.3, 50)
    tau_s = np.zeros_like(qd)
    errors = []
    for d in (2.0, 1.0):
        nominal = THETA + np.array([0, 0, 0, d])
        Y, Phi = regressor(qd, tau_s, nominal, G1, G2)
        F_lin = np.einsum("kn,k->n", Y, THETA) + Phi * np.sign(qd)
        errors.append(np.max(np.abs(F_lin - friction_torque(qd, tau_s, THETA, G1, G2))))
    # halving the offset divides the error by ~4
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.05)


finite = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False)


@given(qd=finite, tau_s=finite, theta=st.tuples(*[st.floats(0.0, 200.0)] * 4), g=st.tuples(*[st.floats(0.0, 10.0)] * 2))
def test_scalar_and_array_forms_agree(
    qd: float, tau_s: float, theta: tuple[float, ...], g: tuple[float, float]
) -> None:
    # the plant and the controllers use the scalar form, the generator and the tests the array form; libm's and
    # numpy's exp may differ in the last bit, hence 1e-14 relative (and 1e-300 absolute, for exp underflow)
    want = float(friction_torque(np.float64(qd), np.float64(tau_s), theta, *g))
    assert friction(qd, tau_s, theta, *g) == pytest.approx(want, rel=1e-14, abs=1e-300)
