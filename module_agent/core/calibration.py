"""Convergence time ``t_c`` and bound ``rho_c`` of eq (53) from fault-free residuals.

The paper determines both "experimentally for each joint module in absence of
fault". Here, from one or more fault-free runs of a module's detector:

- the steady level ``E_ss`` of a run is ``max |e|`` over its last
  ``steady_fraction`` of duration;
- the run has settled at ``t_settle``: the first time after which ``|e|`` never again
  exceeds ``settle_factor * E_ss`` (the tail envelope ``env(t) = max_{s >= t} |e(s)|``
  has come within ``settle_factor`` of the steady level; with the paper's gains the
  adaptation is slow and ``|e|`` keeps shrinking for minutes, so ``settle_factor = 1``
  would wait for the very end of any log);
- ``t_c = time_margin * max(t_settle)`` over runs, and
  ``rho_c = margin * max(env(t_c))``: ``margin`` times the largest ``|e|`` any run
  shows after ``t_c``.

So in every calibration run ``|e| <= rho_c / margin`` after ``t_c``: no false alarm
there, with headroom ``margin``.

A headroom on a maximum is no tail model: minutes of data say little of what hours bring. With
``tail_hours``, ``rho_c`` is instead the level that the largest ``|e|`` of a ``block``-second stretch
exceeds once in ``tail_hours`` of monitoring, on a Gumbel law fitted to the runs' block maxima after
``t_c`` by L-moments (Hosking 1990; Coles 2001, ch. 3), never below the largest ``|e|`` seen:
``rho_c = max(mu - s ln(-ln(1 - p)), e_after_tc)``, ``p = block / (3600 tail_hours)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ModuleCalibration", "block_maxima", "calibrate_residual", "gumbel_l_moments", "settling"]

_EULER_GAMMA = 0.5772156649015329
# the fewest block maxima a Gumbel law is fitted to
_LEAST_BLOCKS = 20


@dataclass(frozen=True, slots=True)
class ModuleCalibration:
    """Result of calibrating one module.

    Attributes:
        t_c: convergence time for eq (53) [s] (``time_margin`` applied).
        rho_c: threshold after ``t_c`` [Nm] (``margin`` applied).
        t_settle: latest settling time over the runs [s].
        e_steady: largest steady-state ``|e|`` over the runs [Nm].
        e_after_tc: largest ``|e|`` after ``t_c`` over the runs [Nm]; ``rho_c = margin * e_after_tc``.
        e_max: largest ``|e|`` over the runs, transient included [Nm].
        margin: safety factor on ``rho_c``.
        time_margin: safety factor on ``t_c``.
        runs: number of runs used.
        duration: shortest run duration [s].
        tail_hours: the return period ``rho_c`` was set for [h] (``None``: ``margin`` on the maximum).
        gumbel: the fitted law's ``(mu, s)`` [Nm], with ``tail_hours``.
        blocks: how many block maxima it was fitted to.
    """

    t_c: float
    rho_c: float
    t_settle: float
    e_steady: float
    e_after_tc: float
    e_max: float
    margin: float
    time_margin: float
    runs: int
    duration: float
    tail_hours: float | None = None
    gumbel: tuple[float, float] | None = None
    blocks: int = 0


def block_maxima(t: ArrayLike, abs_e: ArrayLike, block: float) -> NDArray[np.float64]:
    """The largest ``abs_e`` in each whole ``block``-second stretch of ``t`` [s] (a last partial one left out)."""
    t = np.asarray(t, dtype=np.float64)
    abs_e = np.asarray(abs_e, dtype=np.float64)
    if t.size == 0:
        return np.zeros(0)
    index = np.floor((t - t[0]) / block).astype(np.int64)
    whole = int(np.floor((t[-1] - t[0]) / block + 1e-9))
    keep = index < whole
    out = np.full(whole, -np.inf)
    np.maximum.at(out, index[keep], abs_e[keep])
    found: NDArray[np.float64] = out[np.isfinite(out)]
    return found


def gumbel_l_moments(x: ArrayLike) -> tuple[float, float]:
    """A Gumbel law's ``(mu, s)`` from samples by L-moments: ``s = l2 / ln 2``, ``mu = l1 - gamma s`` (Hosking 1990)."""
    x = np.sort(np.asarray(x, dtype=np.float64))
    n = x.size
    if n < 2:
        raise ValueError("a Gumbel law needs at least 2 samples")
    # the probability-weighted moments b0, b1 and the first two L-moments
    b0 = float(x.mean())
    b1 = float(np.sum(np.arange(n) / (n - 1) * x) / n)
    l1, l2 = b0, 2.0 * b1 - b0
    scale = l2 / math.log(2.0)
    return l1 - _EULER_GAMMA * scale, scale


def settling(
    t: ArrayLike, e: ArrayLike, steady_fraction: float = 0.25, settle_factor: float = 2.0
) -> tuple[float, float]:
    """Settling time and steady level of one fault-free run.

    Args:
        t: time since the detector's first sample [s], increasing.
        e: prediction error of eq (25) at those times [Nm].
        steady_fraction: trailing fraction of the run taken as steady state, in (0, 1).
        settle_factor: settled once ``|e|`` stays below this multiple of the steady level, >= 1.

    Returns:
        ``(t_settle, e_steady)`` in [s] and [Nm].
    """
    t = np.asarray(t, dtype=np.float64)
    abs_e = np.abs(np.asarray(e, dtype=np.float64))
    if t.ndim != 1 or t.shape != abs_e.shape or t.size < 2:
        raise ValueError("t and e must be 1-D, equally long, with at least 2 samples")
    if not 0.0 < steady_fraction < 1.0:
        raise ValueError("steady_fraction must be in (0, 1)")
    t_rel = t - t[0]
    duration = float(t_rel[-1])
    steady = t_rel >= (1.0 - steady_fraction) * duration
    e_steady = float(abs_e[steady].max())
    # tail envelope: max over s >= t of |e(s)|, non-increasing in t
    envelope = np.maximum.accumulate(abs_e[::-1])[::-1]
    above = np.flatnonzero(envelope > settle_factor * e_steady)
    t_settle = 0.0 if above.size == 0 else float(t_rel[min(above[-1] + 1, t_rel.size - 1)])
    return t_settle, e_steady


def calibrate_residual(
    runs: Sequence[tuple[ArrayLike, ArrayLike]],
    margin: float = 1.5,
    time_margin: float = 1.2,
    steady_fraction: float = 0.25,
    settle_factor: float = 2.0,
    fixed: bool = False,
    floor: float = 0.0,
    tail_hours: float | None = None,
    block: float = 1.0,
) -> ModuleCalibration:
    """Calibrate ``t_c`` and ``rho_c`` of one module from fault-free ``(t, e)`` runs.

    Args:
        runs: one ``(t, e)`` pair per fault-free run of this module's detector; ``e`` is what the constant
            ``rho_c`` must cover (``|e| - b`` for a detector whose threshold has a computed part ``b``).
        fixed: a fixed threshold from the first sample (eq (31)): ``t_c = 0`` and ``rho_c`` covers every
            sample of every run.
        floor: the least ``rho_c`` [Nm]: for a threshold whose computed part already covers the runs'
            whole error (eq (30)'s bound), ``rho_c`` is a noise floor, never 0.
        margin: factor > 1 applied to the steady-state bound for ``rho_c``.
        time_margin: factor >= 1 applied to the settling time for ``t_c``.
        steady_fraction: trailing fraction of each run taken as steady state.
        settle_factor: a run has settled once ``|e|`` stays below this multiple of its
            steady level (>= 1).
        tail_hours: set ``rho_c`` on a tail model for this return period [h] instead of ``margin`` on the maximum
            (the module docstring); block: the stretch whose maxima it is fitted to [s].

    Raises:
        ValueError: no run, a bad factor, nothing after ``t_c``, or too few block maxima for the tail model.
    """
    if not runs:
        raise ValueError("at least one run is needed")
    if margin <= 1.0:
        raise ValueError("margin must be > 1")
    if time_margin < 1.0:
        raise ValueError("time_margin must be >= 1")
    if settle_factor < 1.0:
        raise ValueError("settle_factor must be >= 1")
    arrays = [(np.asarray(t, dtype=np.float64), np.abs(np.asarray(e, dtype=np.float64))) for t, e in runs]
    settles, levels, peaks, durations = [], [], [], []
    for t, abs_e in arrays:
        t_settle, e_steady = settling(t, abs_e, steady_fraction, settle_factor)
        settles.append(t_settle)
        levels.append(e_steady)
        peaks.append(float(abs_e.max()))
        durations.append(float(t[-1] - t[0]))
    t_settle = 0.0 if fixed else max(settles)
    t_c = time_margin * t_settle
    e_after = max(float(abs_e[(t - t[0]) >= t_c].max(initial=0.0)) for t, abs_e in arrays)
    if e_after <= 0.0 and floor <= 0.0:
        raise ValueError(
            "|e| is zero after t_c in every run (or t_c is beyond the runs' end): nothing to set rho_c on; "
            "give longer fault-free runs"
        )
    rho_c = margin * e_after
    gumbel: tuple[float, float] | None = None
    maxima = np.zeros(0)
    if tail_hours is not None:
        if not tail_hours > 0.0 or not block > 0.0:
            raise ValueError("tail_hours and block must be > 0")
        after = [(t[t - t[0] >= t_c], abs_e[t - t[0] >= t_c]) for t, abs_e in arrays]
        maxima = np.concatenate([block_maxima(t, abs_e, block) for t, abs_e in after])
        if maxima.size < _LEAST_BLOCKS:
            raise ValueError(
                f"the tail model needs at least {_LEAST_BLOCKS} stretches of {block:g} s after t_c = {t_c:.3g} s, "
                f"the runs give {maxima.size}: give longer fault-free runs"
            )
        mu, scale = gumbel_l_moments(maxima)
        gumbel = (mu, scale)
        # the level a block's maximum passes with probability p: once in tail_hours of blocks
        p = block / (3600.0 * tail_hours)
        rho_c = max(mu - scale * math.log(-math.log1p(-p)), e_after)
    return ModuleCalibration(
        t_c=t_c,
        rho_c=max(rho_c, floor),
        t_settle=t_settle,
        e_steady=max(levels),
        e_after_tc=e_after,
        e_max=max(peaks),
        margin=margin,
        time_margin=time_margin,
        runs=len(runs),
        duration=min(durations),
        tail_hours=tail_hours,
        gumbel=gumbel,
        blocks=int(maxima.size),
    )
