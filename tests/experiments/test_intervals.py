"""The study's exact intervals against published values and their own definitions."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
from hypothesis import given
from hypothesis import strategies as st

from experiments.intervals import binomial_cdf, clopper_pearson, mcnemar_exact, poisson_cdf, poisson_upper


@pytest.mark.parametrize(
    ("k", "upper"),
    # Garwood's one-sided 95 % upper limits (chi2_0.95(2k+2) / 2), as tabled e.g. in Gehrels (1986), Table 1
    [(0, 2.996), (1, 4.744), (2, 6.296), (3, 7.754), (5, 10.513), (10, 16.962)],
)
def test_poisson_upper_bound_matches_the_tabled_limits(k: int, upper: float) -> None:
    assert poisson_upper(k, 1.0) == pytest.approx(upper, abs=1e-3)
    # per hour: the same events over 2 h bound the rate at half
    assert poisson_upper(k, 2.0) == pytest.approx(upper / 2.0, abs=1e-3)


def test_no_false_alarm_in_two_hours_bounds_the_rate_at_1_5_per_hour() -> None:
    # the issue's own reading: 0 in 2 h says < 1.5 per hour at 95 %, 0 in 6 h < 0.5
    assert poisson_upper(0, 2.0) == pytest.approx(-math.log(0.05) / 2.0, rel=1e-9)
    assert poisson_upper(0, 6.0) < 0.5 < poisson_upper(0, 5.9)


@pytest.mark.parametrize(
    ("x", "n", "lo", "hi"),
    [
        (0, 10, 0.0, 1.0 - 0.025 ** (1 / 10)),  # closed forms at the edges
        (10, 10, 0.025 ** (1 / 10), 1.0),
        (5, 10, 0.187086, 0.812914),  # Clopper and Pearson's chart; R's binom.test(5, 10)
        (1, 20, 0.001265, 0.248733),  # R's binom.test(1, 20)
    ],
)
def test_clopper_pearson_matches_known_intervals(x: int, n: int, lo: float, hi: float) -> None:
    got = clopper_pearson(x, n)
    assert got[0] == pytest.approx(lo, abs=1e-6)
    assert got[1] == pytest.approx(hi, abs=1e-6)


@given(st.integers(1, 300), st.data())
def test_clopper_pearson_bounds_solve_their_equations(n: int, data: st.DataObject) -> None:
    x = data.draw(st.integers(0, n))
    lo, hi = clopper_pearson(x, n)
    assert 0.0 <= lo <= x / n <= hi <= 1.0
    # each bound is where its tail holds alpha / 2 = 2.5 %
    if x > 0:
        assert 1.0 - binomial_cdf(x - 1, n, lo) == pytest.approx(0.025, abs=1e-9)
    if x < n:
        assert binomial_cdf(x, n, hi) == pytest.approx(0.025, abs=1e-9)


@pytest.mark.parametrize(
    ("b", "c", "p"),
    [
        (0, 0, 1.0),
        (1, 9, 22 / 1024),  # 2 (C(10,0) + C(10,1)) / 2^10
        (9, 1, 22 / 1024),  # symmetric
        (5, 5, 1.0),
        (0, 6, 2 / 64),
    ],
)
def test_mcnemar_exact_is_the_binomial_test_on_discordant_pairs(b: int, c: int, p: float) -> None:
    assert mcnemar_exact(b, c) == pytest.approx(p, rel=1e-12)


def test_distribution_functions_against_direct_sums() -> None:
    assert poisson_cdf(3, 2.0) == pytest.approx(math.exp(-2.0) * (1 + 2 + 2 + 4 / 3), rel=1e-12)
    assert binomial_cdf(2, 5, 0.3) == pytest.approx(0.7**5 + 5 * 0.3 * 0.7**4 + 10 * 0.09 * 0.7**3, rel=1e-12)
    assert poisson_cdf(-1, 1.0) == binomial_cdf(-1, 4, 0.5) == 0.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: poisson_upper(-1, 1.0), "count"),
        (lambda: poisson_upper(0, 0.0), "exposure"),
        (lambda: poisson_upper(0, 1.0, 1.0), "confidence"),
        (lambda: clopper_pearson(3, 2), "0 <= x <= n"),
        (lambda: mcnemar_exact(-1, 0), "discordant"),
    ],
)
def test_bad_arguments_are_named(call: Callable[[], object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()
