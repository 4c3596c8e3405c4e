"""The diagnosis of a flagged fault: each kind's signature on residuals built here, onset, size, end."""

from __future__ import annotations

import numpy as np
import pytest

from module_agent.core.diagnosis import diagnose, filtered_step_response

ALPHA, BETA, H = 1.0, 10.0, 1e-3
T = np.arange(0.0, 6.0, H)
TAU = 0.3 * np.sin(2 * np.pi * 0.7 * T) + 0.1  # a command that changes sign and level [Nm]
ONSET = 4.0
NOISE = 1e-4  # [Nm]: white noise on e, 5 % of the threshold below
RHO = 0.002  # [Nm]: the threshold that raises the flag


def filtered(u: np.ndarray) -> np.ndarray:
    """f * u, exact for an input held over each sample interval: an independent check of the module's filter."""
    y = np.zeros_like(u)
    a, b = np.exp(-BETA * H), (ALPHA / BETA) * (1 - np.exp(-BETA * H))
    for k in range(1, u.size):
        y[k] = a * y[k - 1] + b * u[k - 1]
    return y


def residual(zeta: np.ndarray, seed: int = 0) -> np.ndarray:
    # a fault zeta = tau_a - tau_cmd moves the residual by -(f * zeta)
    return -filtered(zeta) + np.random.default_rng(seed).normal(0.0, NOISE, T.size)


def flagged_at(e: np.ndarray) -> float:
    return float(T[np.flatnonzero(np.abs(e) > RHO)[0]])


after = T >= ONSET
# (kind, zeta(t), the kind's parameter): every fault here is a few times the smallest visible step
CASES = [
    ("bias", np.where(after, -0.05, 0.0), -0.05),
    ("ramp", np.where(after, 0.2 * (T - ONSET), 0.0), 0.2),
    ("gain_loss", np.where(after, (0.5 - 1.0) * TAU, 0.0), 0.5),
    ("free_swing", np.where(after, -TAU, 0.0), 0.0),
    ("saturation", np.where(after, np.clip(TAU, -0.12, 0.12) - TAU, 0.0), 0.12),
]


@pytest.mark.parametrize(("kind", "zeta", "parameter"), CASES, ids=[c[0] for c in CASES])
def test_each_kind_is_told_by_its_signature(kind: str, zeta: np.ndarray, parameter: float) -> None:
    e = residual(zeta)
    detected = flagged_at(e)
    upto = T <= detected + 0.3  # what the agent has 0.3 s after its flag
    d = diagnose(T[upto], e[upto], TAU[upto], ALPHA, BETA, detected)
    assert d.kind == kind
    assert d.explained > 0.95
    # the size at the last sample: within 5 % (the noise is 1e-4 Nm against zetas of 0.05-0.3 Nm)
    assert d.zeta == pytest.approx(zeta[upto][-1], rel=0.05, abs=2e-3)
    if kind == "saturation":
        # the clip bites only where |tau_cmd| > its level: the onset is when it first bit after 4 s, and
        # the level is found to the grid of |tau_cmd| quantiles
        assert d.parameter == pytest.approx(parameter, rel=0.15)
        assert ONSET - 0.02 <= d.onset <= detected
    else:
        assert d.parameter == pytest.approx(parameter, abs=0.05 * max(1.0, abs(parameter)))
        assert abs(d.onset - ONSET) <= 0.02  # the bound for step-like faults: 20 ms
    assert not d.ended
    # the fitted zeta(t) over the fault so far: within 5 % RMS of the truth (the study's size measure); 30 % for
    # the clip, whose onset is the latest the samples allow (a few ms late here, where it bites hardest)
    span = upto & after
    fitted = d.profile(T[span], TAU[span])
    share = 0.3 if kind == "saturation" else 0.05
    assert np.sqrt(np.mean((fitted - zeta[span]) ** 2)) <= share * np.sqrt(np.mean(zeta[span] ** 2))


# a command near zero from 0.4 s before the onset to 0.3 s after it: a gain loss there changes nothing delivered
QUIET = np.where((T > ONSET - 0.4) & (T < ONSET + 0.3), 0.0, TAU)
# (what, zeta(t), command, the least width the interval must have [s]: what the samples cannot tell)
INTERVAL_CASES = [
    ("a bias step is pinned to a few samples", np.where(after, -0.05, 0.0), TAU, 0.0),
    ("a gain loss while the command is near zero", np.where(after, -0.5 * QUIET, 0.0), QUIET, 0.6),
    ("a ramp from nothing", np.where(after, 0.2 * (T - ONSET), 0.0), TAU, 0.0),
]


@pytest.mark.parametrize(("what", "zeta", "tau", "least_width"), INTERVAL_CASES, ids=[c[0] for c in INTERVAL_CASES])
def test_the_onset_interval_holds_the_onset_and_spans_what_the_samples_cannot_tell(
    what: str, zeta: np.ndarray, tau: np.ndarray, least_width: float
) -> None:
    e = residual(zeta, seed=5)
    detected = flagged_at(e)
    upto = T <= detected + 0.3
    d = diagnose(T[upto], e[upto], tau[upto], ALPHA, BETA, detected)
    assert d.onset_earliest <= d.onset <= d.onset_latest
    assert d.onset_earliest <= ONSET <= d.onset_latest, what
    assert d.onset_latest - d.onset_earliest >= least_width
    if least_width == 0.0:
        # where the data tell, they tell closely: within a filter time constant (1 / beta = 0.1 s here; the support's
        # bound is set for model error, so on white noise it is wide)
        assert d.onset_latest - d.onset_earliest <= 1.5 / BETA


def test_an_onset_the_window_does_not_reach_back_to_is_unbounded_below() -> None:
    """A drift flagged 6 s after it began, looked for in a 2 s window: the samples cannot bound its onset from below."""
    zeta = np.where(after, 0.0005 * (T - ONSET), 0.0)
    e = residual(zeta, seed=8)
    detected = 5.9
    d = diagnose(T, e, TAU, ALPHA, BETA, detected, window=1.0, baseline=0.5)
    assert d.onset_earliest == -np.inf and d.onset <= d.onset_latest


def test_a_clip_s_onset_interval_reaches_back_to_where_the_command_last_passed_its_level() -> None:
    """A clip at 0.3 Nm, the command below it at the onset: it bites only where |tau_cmd| > 0.3, first 0.45 s after
    the onset. An onset anywhere since the command last passed the level is as likely as any later one, up to the
    first bite: the interval spans that."""
    level = 0.3
    zeta = np.where(after, np.clip(TAU, -level, level) - TAU, 0.0)
    e = residual(zeta, seed=6)
    detected = flagged_at(e)
    upto = T <= detected + 0.3
    d = diagnose(T[upto], e[upto], TAU[upto], ALPHA, BETA, detected)
    first_bite = float(T[np.flatnonzero(after & (np.abs(TAU) > level))[0]])
    last_before = float(T[np.flatnonzero(~after & (np.abs(TAU) > level))[-1]])
    assert first_bite - ONSET > 0.4 and ONSET - last_before > 0.5  # the case is what it says
    assert d.kind == "saturation"
    assert d.onset_earliest <= ONSET <= d.onset_latest
    # back to the last pass, forward to the first bite, within 0.1 s (the level is fitted to a grid of |tau_cmd|
    # quantiles, so each end is loose by the command's change over the grid's step, and the support is wide)
    assert d.onset_earliest <= last_before + 0.1
    assert first_bite - 0.1 <= d.onset_latest <= first_bite + 0.1


def test_the_onset_is_found_before_the_detection_and_the_interval_covers_the_size() -> None:
    zeta = np.where(after, 0.03, 0.0)  # a small bias: the flag rises well after the onset
    e = residual(zeta, seed=3)
    detected = flagged_at(e)
    assert detected - ONSET > 0.05
    upto = T <= detected + 0.5
    d = diagnose(T[upto], e[upto], TAU[upto], ALPHA, BETA, detected)
    assert d.kind == "bias"
    assert abs(d.onset - ONSET) < abs(detected - ONSET) / 4
    assert abs(d.zeta - 0.03) <= 3 * d.zeta_ci + 1e-3


def test_a_fault_that_ends_is_said_to_have_ended() -> None:
    zeta = np.where((T >= ONSET) & (T < ONSET + 0.6), -0.08, 0.0)
    e = residual(zeta, seed=5)
    detected = flagged_at(e)
    upto = T <= ONSET + 1.8
    d = diagnose(T[upto], e[upto], TAU[upto], ALPHA, BETA, detected)
    assert d.kind == "bias" and d.ended
    assert d.end is not None and abs(d.end - (ONSET + 0.6)) < 0.1
    # while it lasts, it has not ended
    early = T <= ONSET + 0.5
    assert not diagnose(T[early], e[early], TAU[early], ALPHA, BETA, detected).ended


def test_a_residual_no_kind_explains_is_unknown() -> None:
    # an oscillation unrelated to the command: none of the signatures fits it
    wobble = np.where(after, 0.01 * np.sin(2 * np.pi * 3.1 * (T - ONSET)) * np.exp(-(T - ONSET)), 0.0)
    e = wobble + np.random.default_rng(7).normal(0.0, NOISE, T.size)
    detected = float(T[np.flatnonzero(np.abs(e) > 0.004)[0]])
    upto = T <= detected + 0.5
    assert diagnose(T[upto], e[upto], TAU[upto], ALPHA, BETA, detected).kind == "unknown"


def test_the_step_response_is_eq_18s() -> None:
    s = filtered_step_response(T, ONSET, ALPHA, BETA)
    assert np.all(s[T < ONSET] == 0.0)
    # (alpha / beta)(1 - exp(-beta dt)): a time constant after the onset, 63 % of alpha / beta
    k = np.searchsorted(T, ONSET + 1.0 / BETA)
    assert s[k] == pytest.approx((ALPHA / BETA) * (1 - np.exp(-1.0)), rel=1e-9)
    # and the filter of this test, stepping the same input, agrees to its discretization (O(h))
    assert np.max(np.abs(filtered(after.astype(float)) - s)) < ALPHA * H


@pytest.mark.parametrize(
    ("t", "e", "tau", "detected", "message"),
    [
        (T, T[:-1], TAU, 5.0, "1-D of one length"),
        (T[:5], T[:5], TAU[:5], 0.004, "at least 10 samples"),
        (T[::-1], T, TAU, 5.0, "increasing times"),
        (T[T > 3.5], T[T > 3.5], TAU[T > 3.5], 4.0, "needs 0.6 s of samples before the flag"),
        (T[T < 4.0], T[T < 4.0], TAU[T < 4.0], 4.5, "before the detection"),
    ],
)
def test_bad_inputs_are_named(t, e, tau, detected, message) -> None:
    with pytest.raises(ValueError, match=message):
        diagnose(t, e, tau, ALPHA, BETA, detected)


@pytest.mark.parametrize(
    ("flag_times", "longest"),
    [
        ([], 0.0),
        ([1.0], 0.0),  # one flagged sample: an episode of no length
        ([1.0, 1.2, 1.4], 0.4),  # under FLAG_GAP apart: one episode
        ([1.0, 1.2, 2.0, 2.1], 0.2),  # 0.8 s apart: two episodes, the first the longer
        ([1.0, 1.49, 1.98, 5.0, 5.3], 0.98),  # 0.49 s steps stay one episode
    ],
)
def test_the_longest_flag_episode(flag_times: list[float], longest: float) -> None:
    from module_agent.core import longest_flag_episode

    t = np.round(np.arange(0.0, 6.0, 0.01), 2)
    flags = np.isin(t, np.round(flag_times, 2))
    assert longest_flag_episode(t, flags) == pytest.approx(longest)


def test_the_warm_up_note_only_when_the_samples_start_within_the_look_back() -> None:
    from module_agent.core import LOOK_BACK, warm_up_note

    assert warm_up_note(0.0, LOOK_BACK, BETA) == ""
    note = warm_up_note(26.0, 29.17, BETA)
    assert note.startswith("the samples start 3.17 s before the flag, less than the 6 s the diagnosis looks back")
    assert "first 0.5 s are the filters warming up" in note
