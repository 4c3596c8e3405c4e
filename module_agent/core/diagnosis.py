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

The fault-free residual is not noise alone: it is mostly the model's error, and to first order the
error of the friction parameters and of the rotor inertia, ``e_0 = Y_f (theta - theta_hat) + (f * qdd)
(M - M_hat) + c`` (eq (32)-(33)), a combination of known signals with unknown weights. Those signals are
the **nuisance** (:func:`friction_nuisance`): the fit takes them out over the whole span, a baseline
before the onset window included, so that a detector with a loose model (eq (31)'s computed bound) is
diagnosed as well as an adaptive one (Basseville and Nikiforov 1993, sec. 7.2, nuisance rejection).

For every kind and every candidate onset in a window before the detection, least squares gives
``theta`` with the nuisance's weights, and what it leaves; the generalized likelihood ratio of a known
signature (Willsky and Jones 1976; Basseville and Nikiforov 1993, ch. 7) picks the onset, and the
Bayesian information criterion picks the kind, with one more parameter for saturation's level. The
residual is filtered noise, so the criterion counts one independent sample per filter time constant
``1 / beta``, not one per sample. Only this module's ``t``, ``e``, ``tau_cmd``, ``qd`` and ``tau_s``
are used: the paper's premise holds.

The onset is given with an interval ``[onset_earliest, onset_latest]``: every candidate onset the
likelihood of the found kind supports (deviance ``n_eff log(rss_j / rss_min)`` at most ``ONSET_SUPPORT``,
set on a design draw, the residual being model error and not white noise), hull taken, a clip's level
profiled out. Where the data cannot tell (a clip below its
level, a gain loss while the command is near zero, a ramp that starts from nothing) the interval spans
what they cannot tell; a step is pinned to a few samples.

The confidence interval takes the remaining residual as white, which it is not (model error through
a first-order filter): the intervals are optimistic, and the study measures the real errors
(docs/evaluation.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .filters import foh_coefficients_array
from .friction import regressor
from .params import DetectorParams, ModuleModel

__all__ = [
    "DIAGNOSED_KINDS",
    "Diagnosis",
    "FLAG_GAP",
    "LOOK_BACK",
    "ONSET_SUPPORT",
    "diagnose",
    "diagnose_flag",
    "filtered_step_response",
    "friction_nuisance",
    "longest_flag_episode",
    "settle_time",
    "warm_up_note",
]

F64 = NDArray[np.float64]

DIAGNOSED_KINDS = ("free_swing", "ramp", "saturation", "bias", "gain_loss", "unknown")

# a gain this close to 0 (within its 95 % interval or below this) is free-swinging
_FREE_SWING_GAIN = 0.1
# below this share of the post-onset residual's variance explained, the kind is "unknown"
_EXPLAINED_MIN = 0.5
# saturation levels tried, as quantiles of |tau_cmd| after the onset
_LEVEL_QUANTILES = np.linspace(0.05, 0.95, 19)
_Z95 = 1.959963984540054
# how far before the flag the onset is looked for, and the fault-free baseline before that [s]: the look back a
# diagnosis wants (diagnose's defaults; a log that starts later gives it less, and it shrinks both)
WINDOW = 5.0
BASELINE = 1.0
LOOK_BACK = WINDOW + BASELINE
# flagged samples less than this apart are one flag episode [s]: the supervisor's own-evidence rule reads the
# longest (supervisor.attribution); a fault's flag drops for a moment as its command crosses zero, a
# neighbour's jolt at a fault's rise and another at its end stay two episodes
FLAG_GAP = 0.5
# the filters of eq (18)-(19) forget their start after this many time constants 1 / beta: e^-5, under 1 % of a
# first sample's transient (measured: a detector started mid-log agrees with one started long before to 1e-3 of
# rho_c within 0.22-0.35 s at beta = 10/s: tests/module_agent/test_diagnosis_on_logs.py)
SETTLE_TIME_CONSTANTS = 5.0
# the least span of samples before the flag a diagnosis needs [s]: it then fits a window of 0.3 s after a baseline
# of 0.3 s (window and baseline shrink together, see diagnose)
_LEAST_BEFORE = 0.6
# samples per block of the filter's scan (see _filter)
_BLOCK = 128
# onsets tried in the first pass over the window; the second tries every sample around the best
_COARSE = 250
# the onset interval: the candidates whose deviance n_eff log(rss / rss_min) is at most this. Chi-square's 95 %
# point for one parameter (3.84) would hold if the residual were white with one independent sample per 1 / beta;
# it is model error, and at 3.84 the intervals held the fault's onset in 53-96 % of a design draw's runs (issue 21:
# the two-link arm's 55 fault runs of seed 2028, outside the model's class, which the report never sees); at 50,
# in 96-100 % for every kind there (docs/evaluation.md, "Outside the model's class")
ONSET_SUPPORT = 50.0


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
        theta: the signature's fitted factor: the table's theta, but ``g - 1`` for gain loss and free-swinging
            (``zeta = theta tau_cmd``).
        onset_earliest, onset_latest: the onsets the samples cannot tell from ``onset`` [s] (the module
            docstring): ``onset_earliest <= onset <= onset_latest``; the earliest is ``-inf`` when the samples do not
            bound it from below (the support reaches back to the onset window's start).
    """

    kind: str
    onset: float
    zeta: float
    zeta_ci: float
    parameter: float
    explained: float
    ended: bool
    end: float | None
    theta: float = math.nan
    onset_earliest: float = math.nan
    onset_latest: float = math.nan

    def profile(self, t: F64, tau_cmd: F64) -> F64:
        """The fitted ``zeta(t)`` [Nm] at times ``t`` with commands ``tau_cmd`` (0 before the onset; the fault taken
        as lasting). For ``unknown`` the shape is not known: NaN."""
        t = np.asarray(t, dtype=np.float64)
        tau_cmd = np.asarray(tau_cmd, dtype=np.float64)
        on = t >= self.onset
        if self.kind == "bias":
            zeta = np.full_like(t, self.theta)
        elif self.kind == "ramp":
            zeta = self.theta * (t - self.onset)
        elif self.kind in ("gain_loss", "free_swing"):
            zeta = self.theta * tau_cmd
        elif self.kind == "saturation":
            zeta = self.theta * (np.clip(tau_cmd, -self.parameter, self.parameter) - tau_cmd)
        else:
            return np.full_like(t, np.nan)
        return np.where(on, zeta, 0.0)


def settle_time(beta: float) -> float:
    """How long after a detector's first sample its filters of eq (18)-(19) still carry their start [s].

    Args:
        beta: the filter's pole [1/s].
    """
    # t_settle = SETTLE_TIME_CONSTANTS / beta
    return SETTLE_TIME_CONSTANTS / beta


def longest_flag_episode(t: F64, flags: NDArray[np.bool_], gap: float = FLAG_GAP) -> float:
    """The longest episode of ``flags`` (flagged samples less than ``gap`` apart), first to last [s].

    Args:
        t: sample times [s], increasing.
        flags: each sample's flag D(e) of eq (26).
        gap: flagged samples closer than this are one episode [s].
    """
    ts = np.asarray(t, dtype=np.float64)[np.asarray(flags, dtype=bool)]
    if ts.size == 0:
        return 0.0
    breaks = np.flatnonzero(np.diff(ts) > gap)
    starts = np.concatenate([[0], breaks + 1])
    stops = np.concatenate([breaks, [ts.size - 1]])
    return float(np.max(ts[stops] - ts[starts]))


def warm_up_note(t_start: float, detection_time: float, beta: float) -> str:
    """Why a diagnosis of a flag at ``detection_time`` may differ from a live agent's, or ``""``.

    A detector started at ``t_start`` (a log that begins mid-run) gives the diagnosis less than its
    :data:`LOOK_BACK` before the flag, and its first :func:`settle_time` are the filters warming up: a live
    agent that ran before the log began fits a longer, settled span, and may find another onset or kind.

    Args:
        t_start: the detector's first sample [s].
        detection_time: when the flag rose [s].
        beta: the filter's pole [1/s].
    """
    before = detection_time - t_start
    if before >= LOOK_BACK:
        return ""
    return (
        f"the samples start {before:.2f} s before the flag, less than the {LOOK_BACK:g} s the diagnosis looks back, "
        f"and their first {settle_time(beta):.2g} s are the filters warming up: an agent running before they began "
        "may diagnose otherwise"
    )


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
    """``f * u`` from ``t[0]`` with ``y(t[0]) = 0``, discretized as the detector's own filters are.

    ``u`` may hold several inputs, one per column (``(n, m)``): one pass filters them all.
    """
    h = np.diff(t)
    a, b_prev, b_new = foh_coefficients_array(np.full_like(h, alpha), np.full_like(h, beta), h)
    shape = (-1,) + (1,) * (u.ndim - 1)
    # eq (18), first-order hold: y_k = a_k y_{k-1} + v_k, v_k = b_prev u_{k-1} + b_new u_k
    v = b_prev.reshape(shape) * u[:-1] + b_new.reshape(shape) * u[1:]
    y = np.empty_like(u)
    y[0] = 0.0
    state = np.zeros(u.shape[1:])
    # a scan in blocks: within one, y_k = P_k (y_start + sum_{i<=k} v_i / P_i), P_k the product of the a's so far;
    # blocks short enough that 1 / P stays below e^30 (128 samples at 1 kHz: e^1.3), the Python loop short
    block_len = max(1, min(_BLOCK, int(30.0 / max(beta * float(h.max(initial=0.0)), 1e-12))))
    for start in range(0, v.shape[0], block_len):
        stop = min(start + block_len, v.shape[0])
        p = np.cumprod(a[start:stop]).reshape(shape)
        block = p * (state + np.cumsum(v[start:stop] / p, axis=0))
        y[start + 1 : stop + 1] = block
        state = block[-1]
    return y


def _started_at(t: F64, y: F64, j: int, beta: float) -> F64:
    """``f * (u 1[t >= t_j])`` from ``y = f * u``: the filter's response minus its state at ``t_j`` decaying."""
    out = np.zeros_like(y)
    out[j:] = y[j:] - y[j] * np.exp(-beta * (t[j:] - t[j]))
    return out


def friction_nuisance(
    t: F64,
    qd: F64,
    tau_s: F64,
    alpha: float,
    beta: float,
    theta_nominal: Sequence[float],
    g1: float,
    g2: float,
) -> F64:
    """What a fault-free residual is made of, to first order, for :func:`diagnose` to take out: ``(n, 5)``.

    The columns are eq (11)'s regressor (:func:`~module_agent.core.friction.regressor`, linearized at
    ``theta_nominal``) through the filter ``f``, ``Y_f`` of eq (23), each weighted by a friction
    parameter's error, and the filtered acceleration ``f * qdd = alpha qd - beta (f * qd) - alpha qd(t0)
    exp(-beta (t - t0))`` of eq (22), weighted by the rotor inertia's.

    Args:
        t: sample times [s]; qd: joint velocity [rad/s]; tau_s: joint torque sensor [Nm].
        alpha, beta: the filter of eq (18)-(19) [1/s].
        theta_nominal: ``(B, Fc, Fs, Ftau)`` the regressor is linearized at; g1, g2: eq (6)'s load dependence.
    """
    t = np.asarray(t, dtype=np.float64)
    qd = np.asarray(qd, dtype=np.float64)
    Y, _ = regressor(qd, np.asarray(tau_s, dtype=np.float64), theta_nominal, g1, g2)
    # eq (23): Y_f = f * Y
    Y_f = _filter(t, Y.T, alpha, beta)
    # eq (22): f * qdd from qd, its filtered value (Y_f's first column) and its first sample
    qdd_f = alpha * qd - beta * Y_f[:, 0] - alpha * qd[0] * np.exp(-beta * (t - t[0]))
    out: F64 = np.column_stack([Y_f, qdd_f])
    return out


@dataclass(frozen=True)
class _Onsets:
    """Every candidate onset ``t_j`` against the fit's samples ``t_k`` (from the window's start), as matrices
    ``(candidate, sample)``, and the nuisance's orthonormal basis ``Q`` over those samples."""

    rows: NDArray[np.intp]  # the candidates' sample indices
    first: int  # index of the fit's first sample (the window's start)
    stop: int  # one past the last sample of the fit
    elapsed: F64  # t_k - t_j where k >= j, else 0 [s]
    decay: F64  # exp(-beta (t_k - t_j)) where k >= j, else 0
    live: F64  # 1 where k >= j, else 0
    decay_sq: F64  # sum of d_jk^2 over k >= j, per candidate
    q: F64  # the nuisance's basis over the fit's samples, (samples, m)
    r: F64  # the residual less its nuisance part, over the fit's samples
    r_total: float  # its sum of squares over the whole span (the baseline included)

    @classmethod
    def of(cls, t: F64, rows: NDArray[np.intp], first: int, stop: int, beta: float, span: _Span) -> _Onsets:
        tk = t[first:stop]
        live = (np.arange(first, stop)[None, :] >= rows[:, None]).astype(np.float64)
        elapsed = live * (tk[None, :] - t[rows][:, None])
        decay = live * np.exp(-beta * elapsed)
        cut = slice(first - span.start, stop - span.start)
        return cls(
            rows,
            first,
            stop,
            elapsed,
            decay,
            live,
            np.einsum("jk,jk->j", decay, decay),
            span.q[cut],
            span.r[cut],
            span.r_total,
        )

    def _theta_rss(self, sr: F64, ss: F64) -> tuple[F64, F64]:
        ok = ss > 1e-300
        theta = np.where(ok, sr / np.where(ok, ss, 1.0), 0.0)
        # with the nuisance projected out: rss = |P r|^2 - (s . P r)^2 / |P s|^2
        return theta, np.maximum(self.r_total - theta * sr, 0.0)

    def fit(self, signatures: F64) -> tuple[F64, F64]:
        """Least-squares ``theta`` of ``r ~ theta s_j + nuisance`` for each candidate's signature (a row, zero
        before its onset) and the sum of squares each leaves over the span."""
        sq = signatures @ self.q
        ss = np.einsum("jk,jk->j", signatures, signatures) - np.einsum("jm,jm->j", sq, sq)
        return self._theta_rss(signatures @ self.r, ss)

    def fit_started(self, y: F64) -> tuple[F64, F64]:
        """:meth:`fit` of the signatures ``f * (u 1[t >= t_j])`` for every candidate, from ``y = f * u`` over the
        fit's samples (one input per column of ``y``, ``(samples, inputs)``), without building them.

        A signature is ``s_jk = y_k - y_j d_jk`` on ``k >= j`` (``d`` the decay), so its products are matrix
        products: ``s.v = L (y v) - y_j (d v)`` for any ``v`` (the residual, a nuisance column), and
        ``s.s = L y^2 - 2 y_j (d y) + y_j^2 sum_k d_jk^2``. Returns ``(candidates, inputs)`` arrays.
        """
        yj = y[self.rows - self.first]
        sr = self.live @ (y * self.r[:, None]) - yj * (self.decay @ self.r)[:, None]
        ss = self.live @ (y * y) - 2.0 * yj * (self.decay @ y) + yj * yj * self.decay_sq[:, None]
        n, m = y.shape[1], self.q.shape[1]
        # s.q for each input and nuisance direction: (candidates, inputs, m)
        sq = (self.live @ (y[:, :, None] * self.q[:, None, :]).reshape(-1, n * m)).reshape(-1, n, m)
        sq -= yj[:, :, None] * (self.decay @ self.q)[:, None, :]
        return self._theta_rss(sr, ss - np.einsum("jim,jim->ji", sq, sq))


@dataclass(frozen=True)
class _Span:
    """The samples the fit reads, ``[start, stop)`` (baseline, window and fit span), with the nuisance's
    orthonormal basis and the residual less what the nuisance explains."""

    start: int
    stop: int
    q: F64
    r: F64
    r_total: float

    @classmethod
    def of(cls, e: F64, nuisance: F64, start: int, stop: int) -> _Span:
        n = nuisance[start:stop]
        scale = np.linalg.norm(n, axis=0)
        n = n[:, scale > 0.0] / scale[scale > 0.0]
        u, sv, _ = np.linalg.svd(n, full_matrices=False)
        q = u[:, sv > 1e-9 * sv[0]]  # directions the span tells apart
        r = e[start:stop] - q @ (q.T @ e[start:stop])
        return cls(start, stop, q, r, float(r @ r))


def diagnose(
    t: F64,
    e: F64,
    tau_cmd: F64,
    alpha: float,
    beta: float,
    detection_time: float,
    window: float = WINDOW,
    baseline: float = BASELINE,
    fit_span: float = 1.0,
    step: int = 1,
    nuisance: F64 | None = None,
    first_fit: float = 0.3,
) -> Diagnosis:
    """Diagnose the fault behind a flag from one module's samples.

    Args:
        t: sample times [s], increasing, from at least 0.6 s before the detection; where they do not reach back
            ``window + baseline``, both shrink to what they cover.
        e: the detector's residual at ``t`` [Nm] (eq (24)-(25)).
        tau_cmd: the torque command at ``t`` [Nm].
        alpha, beta: the filter of eq (18)-(19) [1/s].
        detection_time: when the flag rose [s].
        window: how far before the detection the onset is looked for [s]: a slow drift crosses the threshold
            long after it began.
        baseline: fault-free span before the window, where the nuisance's weights are pinned [s].
        fit_span: how long after the detection the kind and size are fitted at most [s]. A first fit over
            ``first_fit`` tells whether (and when) the fault ended; the second runs to that end, or to
            ``fit_span``, or to the last sample, whichever comes first: a fault that ends must not blur its
            kind, one that lasts is told better the longer it is seen. The samples after the fit only tell
            whether the fault has ended.
        step: try every ``step``-th sample as the onset (1: all) around the first pass's best.
        nuisance: ``(n, m)`` signals the fault-free residual is a combination of (:func:`friction_nuisance`);
            a constant is always one. Without them the fit takes out the baseline's level only.

    Raises:
        ValueError: arrays of different lengths, too few samples, or samples that start less than 0.6 s before
            the detection or end before it.
    """
    t = np.asarray(t, dtype=np.float64)
    e = np.asarray(e, dtype=np.float64)
    tau_cmd = np.asarray(tau_cmd, dtype=np.float64)
    if not (t.shape == e.shape == tau_cmd.shape) or t.ndim != 1:
        raise ValueError(f"t, e and tau_cmd must be 1-D of one length (got {t.shape}, {e.shape}, {tau_cmd.shape})")
    if t.size < 10 or not np.all(np.diff(t) > 0):
        raise ValueError("need at least 10 samples with increasing times")
    if t[-1] < detection_time:
        raise ValueError(f"samples end at {t[-1]:.4g} s, before the detection at {detection_time:.4g} s")
    available = detection_time - float(t[0])
    if available < _LEAST_BEFORE:
        raise ValueError(
            f"it needs {_LEAST_BEFORE:g} s of samples before the flag, the samples start {available:.3f} s before it"
        )
    # the window and the baseline the samples cover, at most those asked for
    window = min(window, max(available - baseline, available / 2.0))
    baseline = min(baseline, available - window)
    first = _diagnose_once(t, e, tau_cmd, alpha, beta, detection_time, window, baseline, first_fit, step, nuisance)
    span = min(fit_span, float(t[-1]) - detection_time)
    if first.ended and first.end is not None:
        span = min(span, first.end - detection_time)
    if span <= first_fit:
        return first
    return _diagnose_once(t, e, tau_cmd, alpha, beta, detection_time, window, baseline, span, step, nuisance)


def _diagnose_once(
    t: F64,
    e: F64,
    tau_cmd: F64,
    alpha: float,
    beta: float,
    detection_time: float,
    window: float,
    baseline: float,
    fit_span: float,
    step: int,
    nuisance: F64 | None,
) -> Diagnosis:
    """:func:`diagnose` with one fit span, on checked arrays."""
    start = detection_time - window
    columns = np.ones((t.size, 1))
    if nuisance is not None:
        nuisance = np.asarray(nuisance, dtype=np.float64).reshape(t.size, -1)
        columns = np.column_stack([columns, nuisance])
    window_rows = np.flatnonzero((t >= start) & (t <= detection_time))
    first = int(window_rows[0])  # the signatures start in the window
    n_all = int(np.searchsorted(t, detection_time + fit_span, side="right"))  # the fit's samples: [.., n_all)
    span = _Span.of(e, columns, int(np.searchsorted(t, start - baseline)), n_all)
    fit = slice(first, n_all)
    # gain loss, zeta = (g - 1) tau_cmd, theta = g - 1; saturation, zeta = -(the excess of |tau_cmd| over a
    # level), its level on a grid of |tau_cmd| quantiles: filtered from the window's start on (the earlier
    # samples change nothing, f being linear and time-invariant), all in one pass
    levels = np.unique(np.quantile(np.abs(tau_cmd[fit]), _LEVEL_QUANTILES))
    inputs = np.column_stack([tau_cmd, np.sign(tau_cmd)[:, None] * np.maximum(np.abs(tau_cmd)[:, None] - levels, 0.0)])
    y_fit = _filter(t[fit], inputs[fit], alpha, beta)
    g = alpha / beta
    # kind -> (rss, theta, onset index, saturation level)
    best: dict[str, tuple[float, float, int, float]] = {}

    # kind -> its sum of squares at each onset of the coarse pass (a clip's least over the levels): the onset
    # interval starts from them
    coarse_rss: dict[str, F64] = {}

    def search(rows: NDArray[np.intp], record: dict[str, F64] | None = None) -> None:
        """Every kind's best fit over the candidate onsets ``rows``, kept where it beats what is known (and each
        kind's sum of squares per onset put in ``record``)."""
        onsets = _Onsets.of(t, rows, first, n_all, beta, span)

        def keep(kind: str, theta: F64, rss: F64, level: float = math.nan) -> None:
            i = int(np.argmin(rss))
            if kind not in best or rss[i] < best[kind][0]:
                best[kind] = (float(rss[i]), float(theta[i]), int(rows[i]), level)

        # r = -f * zeta: each signature below is -f * (zeta / theta) from its onset t_j
        bias = onsets.fit(-g * (onsets.live - onsets.decay))  # eq (18) on a step: g (1 - exp(-beta dt))
        ramp = onsets.fit(-g * (onsets.elapsed - (onsets.live - onsets.decay) / beta))  # on dt 1[dt >= 0]
        keep("bias", *bias)
        keep("ramp", *ramp)
        thetas, rsss = onsets.fit_started(y_fit)
        keep("gain_loss", -thetas[:, 0], rsss[:, 0])
        for i, level_i in enumerate(levels):
            keep("saturation", thetas[:, i + 1], rsss[:, i + 1], float(level_i))
        if record is not None:
            record.update(bias=bias[1], ramp=ramp[1], gain_loss=rsss[:, 0], saturation=rsss[:, 1:].min(axis=1))

    # a coarse pass over the window (at most _COARSE onsets), then every sample around each kind's best
    stride = max(step, -(-window_rows.size // _COARSE))
    search(window_rows[::stride], coarse_rss)
    if stride > 1:
        near = np.unique(np.concatenate([np.arange(j - stride + 1, j + stride) for _, _, j, _ in best.values()]))
        search(near[(near >= first) & (near <= window_rows[-1])][:: max(step, 1)])

    # the kind: the least BIC over the span, counting one independent sample per filter time constant
    n_eff = max((t[n_all - 1] - t[span.start]) * beta, 2.0)

    def bic(kind: str) -> float:
        p = 3 if kind == "saturation" else 2
        return float(n_eff * math.log(max(best[kind][0], 1e-300) / max(span.r_total, 1e-300)) + p * math.log(n_eff))

    kind = min(best, key=bic)
    rss, theta, j, level = best[kind]
    j_best = j
    column = 0 if kind == "gain_loss" else 1 + int(np.searchsorted(levels, level))
    if kind == "saturation":
        # a clip is seen only where it bites: every onset between two bites fits about as well, the samples bound
        # it from above only. The onset is that bound: the latest candidate within the likelihood's support
        # interval of the best (n_eff log(rss / rss_min) <= 1, as the kind's criterion counts); its size stays the
        # best fit's
        def latest(rows: NDArray[np.intp]) -> int:
            _, rs = _Onsets.of(t, rows, first, n_all, beta, span).fit_started(y_fit[:, [column]])
            return int(
                rows[np.flatnonzero(n_eff * np.log(np.maximum(rs[:, 0], 1e-300) / max(rss, 1e-300)) <= 1.0).max()]
            )

        j = latest(np.union1d(window_rows[::stride], [j]))
        if stride > 1:
            j = latest(np.arange(j, min(j + stride, int(window_rows[-1]) + 1)))
    # a clip's onset interval with its level profiled out (every level of the grid: a level a little off moves
    # where it bites); gain loss's is its own column
    y_kind = {"gain_loss": y_fit[:, :1], "saturation": y_fit[:, 1:]}.get(kind, y_fit[:, :0])
    earliest, latest_row = _onset_support(
        lambda rows: _kind_rss(kind, _Onsets.of(t, rows, first, n_all, beta, span), g, beta, y_kind),
        window_rows,
        stride,
        (j, j_best),
        n_eff,
        coarse_rss[kind],
    )
    # the winner's signature over every sample, past the fit too (for the end of the fault)
    if kind == "bias":
        s = -filtered_step_response(t, float(t[j]), alpha, beta)
    elif kind == "ramp":
        s = -_filtered_ramp_response(t, float(t[j]), alpha, beta)
    else:  # the same filter from the window's start to the last sample
        s = np.zeros_like(t)
        s[first:] = _started_at(t[first:], _filter(t[first:], inputs[first:, column], alpha, beta), j - first, beta)
        if kind == "gain_loss":
            s = -s
    # the nuisance's weights with the fault's fit, to take it out of every sample (the end needs the later ones)
    inside = slice(span.start, span.stop)
    weights, *_ = np.linalg.lstsq(columns[inside], e[inside] - theta * s[inside], rcond=None)
    r = e - columns @ weights
    post = slice(j, n_all)
    left = r[post] - theta * s[post]
    explained = max(0.0, 1.0 - float(left @ left) / float(r[post] @ r[post])) if r[post] @ r[post] > 0 else 0.0
    onset = float(t[j])
    s_perp = s[inside] - span.q @ (span.q.T @ s[inside])
    ss = float(s_perp @ s_perp)
    dof = max(span.stop - span.start - span.q.shape[1] - 2, 1)
    theta_sd = math.sqrt(rss / dof / ss) if ss > 0.0 else math.inf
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
        theta=theta,
        onset_earliest=float(t[earliest]) if earliest >= 0 else -math.inf,
        onset_latest=float(t[latest_row]),
    )


def _kind_rss(kind: str, onsets: _Onsets, g: float, beta: float, y_kind: F64) -> F64:
    """The sum of squares ``kind``'s fit leaves at each of ``onsets``' candidates (``y_kind``: the filtered inputs of
    gain loss, or of every saturation level, ``(samples, inputs)``; the least over them)."""
    if kind == "bias":
        return onsets.fit(-g * (onsets.live - onsets.decay))[1]
    if kind == "ramp":
        return onsets.fit(-g * (onsets.elapsed - (onsets.live - onsets.decay) / beta))[1]
    rss: F64 = onsets.fit_started(y_kind)[1].min(axis=1)
    return rss


def _onset_support(
    rss_of: Callable[[NDArray[np.intp]], F64],
    window_rows: NDArray[np.intp],
    stride: int,
    known: tuple[int, int],
    n_eff: float,
    grid_rss: F64,
) -> tuple[int, int]:
    """The first and last sample indices whose onset the found kind's likelihood supports (:data:`ONSET_SUPPORT`),
    the estimate and the best fit's onset (``known``) among them: on the coarse grid first (``grid_rss``: the sums
    of squares the search found at ``window_rows[::stride]``), then every sample between each end and the grid's
    next unsupported candidate."""
    grid = window_rows[::stride]
    extra = np.setdiff1d(np.asarray(known, dtype=np.intp), grid)
    coarse = np.concatenate([grid, extra])
    rss = np.concatenate([grid_rss, rss_of(extra)]) if extra.size else np.asarray(grid_rss, dtype=np.float64)
    order = np.argsort(coarse, kind="stable")
    coarse, rss = coarse[order], rss[order]
    least = float(rss.min())

    def supported(r: F64) -> NDArray[np.bool_]:
        # deviance of each candidate against the least sum of squares found
        out: NDArray[np.bool_] = n_eff * np.log(np.maximum(r, 1e-300) / max(least, 1e-300)) <= ONSET_SUPPORT
        return out

    inside = np.flatnonzero(supported(rss) | np.isin(coarse, known))
    lo_k, hi_k = int(inside.min()), int(inside.max())
    lo, hi = int(coarse[lo_k]), int(coarse[hi_k])
    if stride > 1 and lo_k > 0:
        between = np.arange(int(coarse[lo_k - 1]) + 1, lo)
        if between.size:
            ok = between[supported(rss_of(between))]
            lo = int(ok.min()) if ok.size else lo
    if stride > 1 and hi_k < coarse.size - 1:
        between = np.arange(hi + 1, int(coarse[hi_k + 1]))
        if between.size:
            ok = between[supported(rss_of(between))]
            hi = int(ok.max()) if ok.size else hi
    # a candidate is the first sample a fault reaches, so its onset lies after the sample before it: one more sample
    # back; and one either side, as an onset between two samples reaches the filter through the hold of eq (18)'s
    # discretization, so the best candidate may be the sample before it or after
    # (-1: the support reaches the window's start, the samples do not bound the onset from below)
    return (lo - 2 if lo - 2 >= int(window_rows[0]) else -1), min(hi + 1, int(window_rows[-1]))


def diagnose_flag(
    t: F64,
    e: F64,
    qd: F64,
    tau_s: F64,
    tau_cmd: F64,
    model: ModuleModel,
    params: DetectorParams,
    detection_time: float,
    window: float = WINDOW,
    baseline: float = BASELINE,
    fit_span: float = 1.0,
    first_fit: float = 0.3,
) -> Diagnosis:
    """:func:`diagnose` of a module's detector's flag, with the nuisance of :func:`friction_nuisance` from the
    module's own ``qd`` and ``tau_s``, its model's ``g1`` and ``g2`` and its ``params``' filter and
    ``theta_hat0``; ``window``, ``baseline``, ``fit_span`` and ``first_fit`` as there."""
    nuisance = friction_nuisance(t, qd, tau_s, params.alpha, params.beta, params.theta_hat0, model.g1, model.g2)
    return diagnose(
        t,
        e,
        tau_cmd,
        params.alpha,
        params.beta,
        detection_time,
        window=window,
        baseline=baseline,
        fit_span=fit_span,
        nuisance=nuisance,
        first_fit=first_fit,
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
