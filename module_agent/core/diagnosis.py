"""What a flagged fault is, from the module's own residual: onset, kind, size, and whether it ended.

A fault changes what the actuator delivers: ``tau_a = tau_cmd + zeta(t)`` [Nm] (free-swinging:
``zeta = -tau_cmd``). The model estimate follows what was delivered, the measured motion and torque
being those of ``tau_a``, so the residual of eq (24)-(25) moves by the fault through the filter of
eq (18)-(19): ``e(t) = e_0(t) - (f * zeta)(t)``, ``f(t) = alpha exp(-beta t)``, ``e_0`` the fault-free
residual. Each kind of fault is a signature with one linear parameter ``theta`` once its onset ``t0``
(and, for saturation, its level) is fixed:

============  =====================================  ==============================
kind          zeta(t) for t >= t0                    theta
============  =====================================  ==============================
bias          ``theta``                              the step [Nm]
ramp          ``theta (t - t0)``                     the drift rate [Nm/s]
gain_loss     ``(theta - 1) tau_cmd``                the gain [-] (0: free-swinging)
saturation    ``clip(tau_cmd, -L, L) - tau_cmd``     its scale (1 for a clean clip)
============  =====================================  ==============================

For every kind and every candidate onset in a window before the detection, least squares gives
``theta`` and what it explains; the generalized likelihood ratio of a known signature in white noise
(Willsky and Jones 1976; Basseville and Nikiforov 1993, ch. 7) picks the onset, and the Bayesian
information criterion picks the kind, with one more parameter for saturation's level. Only this
module's ``t``, ``e`` and ``tau_cmd`` are used: the paper's premise holds.

The noise is taken white for the confidence intervals; the fault-free residual is not (it is model
error through a first-order filter), so the intervals are optimistic and the study measures the
real errors (docs/evaluation.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .filters import foh_coefficients_array

__all__ = ["DIAGNOSED_KINDS", "Diagnosis", "diagnose", "filtered_step_response"]

F64 = NDArray[np.float64]

DIAGNOSED_KINDS = ("free_swing", "ramp", "saturation", "bias", "gain_loss", "unknown")

# a gain this close to 0 (within its 95 % interval or below this) is free-swinging
_FREE_SWING_GAIN = 0.1
# below this share of the post-onset residual's variance explained, the kind is "unknown"
_EXPLAINED_MIN = 0.5
# saturation levels tried, as quantiles of |tau_cmd| after the onset
_LEVEL_QUANTILES = np.linspace(0.05, 0.95, 19)
_Z95 = 1.959963984540054


@dataclass(frozen=True)
class Diagnosis:
    """The fault a module's residual shows, estimated once its flag rose.

    Attributes:
        kind: one of ``DIAGNOSED_KINDS``.
        onset: estimated start of the fault [s] (not when it crossed the threshold).
        zeta: the actuator's output error ``tau_a - tau_cmd`` [Nm] at the end of the fit (``fit_span`` after
            the detection, or the last sample if sooner).
        zeta_ci: half-width of zeta's 95 % interval [Nm] (white-noise assumption).
        parameter: the kind's parameter: bias [Nm], ramp rate [Nm/s], gain [-], saturation level [Nm].
        explained: share of the post-onset residual's variance the fit explains [0, 1].
        ended: the residual has gone back to what the fault-free model predicts.
        end: estimated end of the fault [s], when ``ended``.
    """

    kind: str
    onset: float
    zeta: float
    zeta_ci: float
    parameter: float
    explained: float
    ended: bool
    end: float | None


def filtered_step_response(t: F64, t0: float, alpha: float, beta: float) -> F64:
    """``(f * 1[t >= t0])(t)`` in closed form: ``(alpha / beta)(1 - exp(-beta (t - t0)))`` after ``t0``, else 0."""
    dt = np.maximum(t - t0, 0.0)
    # eq (18): the step through f
    return (alpha / beta) * -np.expm1(-beta * dt)


def _filtered_ramp_response(t: F64, t0: float, alpha: float, beta: float) -> F64:
    dt = np.maximum(t - t0, 0.0)
    # f * ((t - t0) 1[t >= t0]) = (alpha / beta) (dt - (1 - exp(-beta dt)) / beta)
    return (alpha / beta) * (dt + np.expm1(-beta * dt) / beta)


def _filter(t: F64, u: F64, alpha: float, beta: float) -> F64:
    """``f * u`` from ``t[0]`` with ``y(t[0]) = 0``, discretized as the detector's own filters are."""
    h = np.diff(t)
    a, b_prev, b_new = foh_coefficients_array(np.full_like(h, alpha), np.full_like(h, beta), h)
    y = np.empty_like(u)
    y[0] = 0.0
    acc = 0.0
    for k in range(1, len(u)):
        # eq (18), first-order hold: y_k = a y_{k-1} + b_prev u_{k-1} + b_new u_k
        acc = a[k - 1] * acc + b_prev[k - 1] * u[k - 1] + b_new[k - 1] * u[k]
        y[k] = acc
    return y


def _started_at(t: F64, y: F64, j: int, beta: float) -> F64:
    """``f * (u 1[t >= t_j])`` from ``y = f * u``: the filter's response minus its state at ``t_j`` decaying."""
    out = np.zeros_like(y)
    out[j:] = y[j:] - y[j] * np.exp(-beta * (t[j:] - t[j]))
    return out


def _best_fit(r: F64, s: F64, post: slice) -> tuple[float, float]:
    """Least-squares ``theta`` of ``r ~ theta s`` over ``post`` and the sum of squares it leaves."""
    ss = float(s[post] @ s[post])
    if ss <= 0.0:
        return 0.0, float(r[post] @ r[post])
    theta = float(s[post] @ r[post]) / ss
    res = r[post] - theta * s[post]
    return theta, float(res @ res)


def diagnose(
    t: F64,
    e: F64,
    tau_cmd: F64,
    alpha: float,
    beta: float,
    detection_time: float,
    window: float = 0.5,
    baseline: float = 1.0,
    fit_span: float = 0.3,
    step: int = 1,
) -> Diagnosis:
    """Diagnose the fault behind a flag from one module's samples.

    Args:
        t: sample times [s], increasing; they must reach back ``window + baseline`` before the detection.
        e: the detector's residual at ``t`` [Nm] (eq (24)-(25)).
        tau_cmd: the torque command at ``t`` [Nm].
        alpha, beta: the filter of eq (18)-(19) [1/s].
        detection_time: when the flag rose [s].
        window: how far before the detection the onset is looked for [s].
        baseline: fault-free span before the window whose mean residual is taken off [s].
        fit_span: how long after the detection the kind and size are fitted [s]; the samples after that
            only tell whether the fault has ended (a fault that ends must not blur its kind).
        step: try every ``step``-th sample as the onset (1: all).

    Raises:
        ValueError: arrays of different lengths, too few samples, or times that do not cover the window.
    """
    t = np.asarray(t, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    tau_cmd = np.asarray(tau_cmd, dtype=np.float64)
    if not (t.shape == e.shape == tau_cmd.shape) or t.ndim != 1:
        raise ValueError(f"t, e and tau_cmd must be 1-D of one length (got {t.shape}, {e.shape}, {tau_cmd.shape})")
    if t.size < 10 or not np.all(np.diff(t) > 0):
        raise ValueError("need at least 10 samples with increasing times")
    start = detection_time - window
    if t[0] > start - baseline * 0.5:
        raise ValueError(f"samples start at {t[0]:.4g} s; the diagnosis needs them from {start - baseline:.4g} s")
    if t[-1] < detection_time:
        raise ValueError(f"samples end at {t[-1]:.4g} s, before the detection at {detection_time:.4g} s")
    before = (t >= start - baseline) & (t < start)
    # the fault-free residual's level before the window: what the fault adds to
    r = e - (float(np.mean(e[before])) if before.any() else 0.0)
    candidates = np.flatnonzero((t >= start) & (t <= detection_time))[::step]
    y_cmd = _filter(t, tau_cmd, alpha, beta)
    n_all = int(np.searchsorted(t, detection_time + fit_span, side="right"))  # the fit's samples: [.., n_all)
    # kind -> (rss, theta, onset index, saturation level, the signature at that onset)
    best: dict[str, tuple[float, float, int, float, F64]] = {}
    for j in candidates:
        post = slice(int(j), n_all)
        t0 = float(t[j])
        # r = -f * zeta: each signature below is -f * (zeta / theta)
        sigs = {
            "bias": -filtered_step_response(t, t0, alpha, beta),
            "ramp": -_filtered_ramp_response(t, t0, alpha, beta),
            "gain_loss": -_started_at(t, y_cmd, int(j), beta),  # zeta = (g - 1) tau_cmd: theta = g - 1
        }
        for kind, s in sigs.items():
            theta, rss = _best_fit(r, s, post)
            if kind not in best or rss < best[kind][0]:
                best[kind] = (rss, theta, int(j), math.nan, s)
    # saturation: its level on a grid of |tau_cmd| quantiles, its onset among the same candidates
    after = (t >= float(t[candidates[0]])) & (np.arange(t.size) < n_all)
    levels = np.quantile(np.abs(tau_cmd[after]), _LEVEL_QUANTILES) if after.any() else np.array([])
    for level in np.unique(levels):
        excess = np.sign(tau_cmd) * np.maximum(np.abs(tau_cmd) - level, 0.0)
        y_ex = _filter(t, excess, alpha, beta)
        for j in candidates:
            s = _started_at(t, y_ex, int(j), beta)  # zeta = -excess: r = +f * excess
            theta, rss = _best_fit(r, s, slice(int(j), n_all))
            if "saturation" not in best or rss < best["saturation"][0]:
                best["saturation"] = (rss, theta, int(j), float(level), s)

    # the kind: the least BIC over the post-onset samples of the earliest candidate (one span for all)
    first = int(candidates[0])
    n = n_all - first
    total = float(r[first:n_all] @ r[first:n_all])

    def unexplained(kind: str) -> float:
        rss, _, j, _, _ = best[kind]
        # what lies before this kind's onset is left as it is (its own residual counts)
        return rss + float(r[first:j] @ r[first:j])

    def bic(kind: str) -> float:
        p = 3 if kind == "saturation" else 2
        return n * math.log(max(unexplained(kind), 1e-300) / n) + p * math.log(n)

    kind = min(best, key=bic)
    rss, theta, j, level, s = best[kind]
    explained = max(0.0, 1.0 - unexplained(kind) / total) if total > 0.0 else 0.0
    onset = float(t[j])
    post = slice(j, n_all)
    dof = max(n_all - j - 2, 1)
    sigma2 = rss / dof
    # zeta at the end of the fit and its interval, from theta's: zeta = theta x unit
    last = n_all - 1
    if kind == "bias":
        unit, parameter = 1.0, theta
    elif kind == "ramp":
        unit, parameter = float(t[last] - onset), theta
    elif kind == "gain_loss":
        unit, parameter = float(tau_cmd[last]), theta + 1.0
    else:
        unit, parameter = -math.copysign(max(abs(float(tau_cmd[last])) - level, 0.0), float(tau_cmd[last])), level
    ss = float(s[post] @ s[post])
    theta_sd = math.sqrt(sigma2 / ss) if ss > 0.0 else math.inf
    zeta = theta * unit
    zeta_ci = _Z95 * theta_sd * abs(unit)
    if kind == "gain_loss" and abs(parameter) <= max(_FREE_SWING_GAIN, _Z95 * theta_sd):
        kind = "free_swing"
    if explained < _EXPLAINED_MIN:
        kind = "unknown"
    ended, end = _ended(t, r, s * theta, j, beta)
    return Diagnosis(
        kind=kind,
        onset=onset,
        zeta=zeta,
        zeta_ci=zeta_ci,
        parameter=parameter,
        explained=explained,
        ended=ended,
        end=end,
    )


def _ended(t: F64, r: F64, fit: F64, j: int, beta: float) -> tuple[bool, float | None]:
    """Whether the fault stopped: a fit whose fault ends at some ``t1`` (its filtered effect decaying from
    there) leaves less than half the squares of the lasting fit over the samples after ``t1``."""
    n = t.size
    settle = 3.0 / beta  # the filter's memory: an end needs this much residual after it to be seen
    ends = np.flatnonzero((t > t[j] + 1.0 / beta) & (t < t[-1] - settle))
    best: tuple[float, float] | None = None
    for k in ends[:: max(1, len(ends) // 200)]:
        after = slice(int(k), n)
        # after t1 the fault's filtered effect decays like the filter's state
        decayed = fit[k] * np.exp(-beta * (t[after] - t[k]))
        lasting = float(((r[after] - fit[after]) ** 2).sum())
        ending = float(((r[after] - decayed) ** 2).sum())
        if ending < 0.5 * lasting and (best is None or ending / lasting < best[0]):
            best = (ending / lasting, float(t[k]))
    if best is None:
        return False, None
    return True, best[1]
