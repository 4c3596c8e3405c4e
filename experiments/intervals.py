"""Exact intervals and tests for the study's counts: false alarms, detections, paired comparisons.

- :func:`poisson_upper`: the one-sided upper confidence bound on a rate from ``k`` events over an exposure
  (Garwood 1936): 0 false alarms in 2 h bound the rate below 1.50 per hour at 95 %, not at 0.
- :func:`clopper_pearson`: the exact two-sided interval on a proportion (Clopper and Pearson 1934).
- :func:`mcnemar_exact`: the exact two-sided McNemar test on paired outcomes (the same fault runs seen by
  two detectors): a binomial test on the discordant pairs.

Each inverts a binomial or Poisson distribution function by bisection, from :func:`math.lgamma`: no
SciPy. The bounds are exact to about 1e-12 of the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable

__all__ = ["binomial_cdf", "clopper_pearson", "mcnemar_exact", "poisson_cdf", "poisson_upper"]

_BISECTIONS = 100  # halves [0, hi] to below 1e-12 of it for every parameter range used here


def poisson_cdf(k: int, lam: float) -> float:
    """``P(X <= k)`` for ``X ~ Poisson(lam)``."""
    if k < 0:
        return 0.0
    if lam <= 0.0:
        return 1.0
    # sum_{i <= k} exp(-lam) lam^i / i!, each term in logs (large lam, large k)
    return min(1.0, math.fsum(math.exp(i * math.log(lam) - lam - math.lgamma(i + 1)) for i in range(k + 1)))


def binomial_cdf(k: int, n: int, p: float) -> float:
    """``P(X <= k)`` for ``X ~ Binomial(n, p)``."""
    if k < 0:
        return 0.0
    if k >= n or p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    lp, lq = math.log(p), math.log1p(-p)
    log_n = math.lgamma(n + 1)
    terms = (
        math.exp(log_n - math.lgamma(i + 1) - math.lgamma(n - i + 1) + i * lp + (n - i) * lq) for i in range(k + 1)
    )
    return min(1.0, math.fsum(terms))


def _bisect(f: Callable[[float], float], lo: float, hi: float) -> float:
    """The root of an increasing ``f`` on ``[lo, hi]`` (``f(lo) <= 0 <= f(hi)``)."""
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def poisson_upper(k: int, exposure: float, confidence: float = 0.95) -> float:
    """The one-sided upper bound on a rate [events per unit of ``exposure``] from ``k`` events.

    The ``lam`` with ``P(X <= k | lam) = 1 - confidence``, divided by the exposure (Garwood's exact bound;
    ``chi2_{conf}(2k + 2) / 2``): for 0 events, ``-ln(0.05) = 3.00`` events.

    Args:
        k: events seen (false alarms).
        exposure: what they were seen over, e.g. monitored hours (> 0).
        confidence: of the bound, in (0, 1).

    Raises:
        ValueError: a negative count, an exposure not above 0, or a confidence outside (0, 1).
    """
    if k < 0:
        raise ValueError(f"the count must be >= 0, got {k}")
    if not exposure > 0.0:
        raise ValueError(f"the exposure must be > 0, got {exposure}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"the confidence must be in (0, 1), got {confidence}")
    alpha = 1.0 - confidence
    hi = 10.0 + 10.0 * k  # P(X <= k | 10 + 10 k) is far below any alpha used
    lam = _bisect(lambda m: alpha - poisson_cdf(k, m), 0.0, hi)
    return lam / exposure


def clopper_pearson(x: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact two-sided interval on a proportion from ``x`` successes in ``n`` trials.

    Lower: the ``p`` with ``P(X >= x | p) = alpha / 2`` (0 for ``x = 0``); upper: the ``p`` with
    ``P(X <= x | p) = alpha / 2`` (1 for ``x = n``).

    Raises:
        ValueError: counts outside ``0 <= x <= n``, ``n < 1``, or a confidence outside (0, 1).
    """
    if n < 1 or not 0 <= x <= n:
        raise ValueError(f"need 0 <= x <= n and n >= 1, got x={x}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"the confidence must be in (0, 1), got {confidence}")
    half = 0.5 * (1.0 - confidence)
    # P(X >= x | p) = 1 - P(X <= x - 1 | p) grows with p; P(X <= x | p) falls with p
    lower = 0.0 if x == 0 else _bisect(lambda p: (1.0 - binomial_cdf(x - 1, n, p)) - half, 0.0, 1.0)
    upper = 1.0 if x == n else _bisect(lambda p: half - binomial_cdf(x, n, p), 0.0, 1.0)
    return lower, upper


def mcnemar_exact(b: int, c: int) -> float:
    """The exact two-sided McNemar p-value from the discordant pairs of two paired classifiers.

    Args:
        b: runs the first detected and the second missed; c: the other way round.

    Under the null both kinds of discordance are equally likely, ``b ~ Binomial(b + c, 1/2)``; the p-value is
    ``min(1, 2 P(X <= min(b, c)))`` (1 when there is no discordant pair).

    Raises:
        ValueError: a negative count.
    """
    if b < 0 or c < 0:
        raise ValueError(f"the discordant counts must be >= 0, got {b} and {c}")
    n = b + c
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * binomial_cdf(min(b, c), n, 0.5))
