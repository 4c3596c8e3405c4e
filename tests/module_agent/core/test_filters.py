"""Exact first-order-hold discretization of eq (18)-(19)."""

from __future__ import annotations

from decimal import Decimal, getcontext

import numpy as np
import pytest

from module_agent.core import foh_coefficients, foh_coefficients_array


def exact_response(alpha: float, beta: float, y0: float, u0: float, u1: float, h: float) -> float:
    """Closed-form solution of dy/dt = -beta y + alpha u(t), u linear from u0 to u1 over [0, h].

    Evaluated in 60-digit decimal arithmetic: the closed form cancels badly for small beta h.
    """
    getcontext().prec = 60
    al, be, y, a0, a1, hh = (Decimal(repr(v)) for v in (alpha, beta, y0, u0, u1, h))
    c = (a1 - a0) / hh
    # particular solution of dy/dt = -beta y + alpha (u0 + c t): y_p = A + B t
    B = al * c / be
    A = (al * a0 - B) / be
    return float(A + B * hh + (y - A) * (-be * hh).exp())


@pytest.mark.parametrize("h", [1e-7, 1e-5, 9.99e-5, 1e-4, 1.01e-4, 1e-3, 3.3e-3, 0.05, 1.0, 30.0])
@pytest.mark.parametrize("beta", [0.5, 10.0, 200.0])
def test_foh_is_exact_for_inputs_linear_between_samples(h: float, beta: float) -> None:
    alpha = 1.0
    a, bp, bn = foh_coefficients(alpha, beta, h)
    for y0, u0, u1 in [(0.0, 1.0, 1.0), (0.3, -2.0, 5.0), (-1.0, 0.0, 0.7)]:
        got = a * y0 + bp * u0 + bn * u1
        want = exact_response(alpha, beta, y0, u0, u1, h)
        # relative 1e-12: both sides are closed forms; the series branch (beta h < 1e-3) is exact to x^4/720
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("h", [1e-9, 1e-4, 1e-3, 0.1, 10.0])
def test_dc_gain_is_alpha_over_beta(h: float) -> None:
    # a constant input u gives the steady state y = alpha/beta u: bp + bn = alpha/beta (1 - a)
    alpha, beta = 2.0, 10.0
    a, bp, bn = foh_coefficients(alpha, beta, h)
    assert bp + bn == pytest.approx(alpha / beta * (1.0 - a), rel=1e-12)


def test_array_form_agrees_with_scalar_form() -> None:
    h = np.array([1e-8, 5e-5, 1e-4, 9.9e-5, 1e-3, 0.02, 3.0])
    beta = np.full_like(h, 10.0)
    alpha = np.full_like(h, 1.0)
    A, BP, BN = foh_coefficients_array(alpha, beta, h)
    for k, hk in enumerate(h):
        a, bp, bn = foh_coefficients(1.0, 10.0, float(hk))
        assert (A[k], BP[k], BN[k]) == pytest.approx((a, bp, bn), rel=1e-13, abs=0.0)


def test_series_and_closed_form_agree_at_the_switch() -> None:
    # both branches evaluated at the same beta h = 1e-3, each checked against the 60-digit reference:
    # the series is exact to x^4/144 ~ 7e-15 there, the closed form loses ~1e-13 to cancellation
    x = 1e-3
    series = (0.5 - x / 3.0 + x * x / 8.0 - x**3 / 30.0, 0.5 - x / 6.0 + x * x / 24.0 - x**3 / 120.0)
    closed_prev = (-np.expm1(-x) - x * np.exp(-x)) / (x * x)
    closed = (closed_prev, -np.expm1(-x) / x - closed_prev)
    getcontext().prec = 60
    X = Decimal(repr(x))
    a = (-X).exp()
    ref_prev = (1 - a - X * a) / (X * X)
    ref = (float(ref_prev), float((1 - a) / X - ref_prev))
    for s_, c_, r_ in zip(series, closed, ref, strict=True):
        assert s_ == pytest.approx(r_, rel=1e-14)
        assert c_ == pytest.approx(r_, rel=1e-12)
