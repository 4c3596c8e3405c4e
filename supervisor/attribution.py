"""Primary or consequential: which latched faults follow another module's.

A fault on one actuator moves the whole chain: the other modules' torque sensors see it, and
their models, which explain their own rotor only, may miss the jolt for a few milliseconds. That
raises their flags too (the study's "neighbour flags"). Each agent sees only its own module and
cannot tell; the supervisor sees every module and applies this rule, on sample times only (no
clock is read here, none is needed):

An alarm on module ``j`` is **consequential** of the alarm on module ``i`` when

1. the two are coupled: both in the chain (``reach`` hops apart at most; the whole chain by default,
   its inertia coupling every joint to every other), or no topology is known;
2. ``i`` flagged first (or at the same sample, with the earlier onset), and ``j``'s flag rose while
   ``i``'s fault went on, or within ``window`` of its end (a fault's end is a jolt as well: the soak's
   neighbour flags came as faults ended). A fault goes on from its flag to the end its diagnosis
   found, or for good when none was found: a free-swinging link keeps shaking the chain;
3. when ``j``'s diagnosis is an actuator fault's signature (``credible``: of a known kind, explaining at
   least ``credible_fit`` of its residual; a jolt's residual is no such signature, and its "onset" means
   little), ``j``'s estimated onset is not before ``i``'s by more than ``onset_tolerance``, and (with
   ``own_onset``) ``j``'s onset interval meets one of ``i``'s transitions: ``i``'s onset interval, or its
   end, each widened by ``onset_tolerance`` (its end by ``window`` after it). The chain's coupling is
   immediate, so a jolt starts when its cause changes; a signature that starts while nothing changed on
   ``i`` is ``j``'s own fault (a second real fault 0-3 s after the first, issue 21), and so is one whose
   samples do not bound its onset from below (it began before its onset window, seconds before its flag);
4. ``j``'s own evidence has not persisted: no flag episode of ``j``'s since its latch (flagged samples
   less than the agent's ``FLAG_GAP``, 0.5 s, apart) has lasted ``own_evidence``. A flag that keeps
   rising that long is not a jolt's transient, which dies out within the filter's memory (a few
   ``1 / beta``): it is a fault of ``j``'s own, and primary. Two jolts, at the other fault's rise and
   at its end, are two short episodes, not one long one.

Only a primary alarm is a source: a flag that follows only another consequential one (a jolt whose
end was never found, say) is not held by it. Every other alarm is **primary**.

Where it can be wrong (docs/architecture.md, "Primary and consequential alarms"): a real second
fault while the first goes on, whose flag never stays up for ``own_evidence`` and whose diagnosis is
no credible signature or starts within ``onset_tolerance`` of the first's onset or end, is held as
consequential (an intermittent one that flickers); a first fault whose end its agent misses holds
every later short flag as its consequence; a jolt whose transient lasts beyond ``own_evidence``
(a heavy link falling free) is promoted to primary.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["Alarm", "AttributionRule", "attribute"]


@dataclass(frozen=True)
class Alarm:
    """A latched fault as the supervisor knows it; every time is the module's sample time [s].

    Attributes:
        module: module id.
        detection_time: when its flag rose [s].
        onset: its diagnosis's estimated onset [s], once known.
        end: its diagnosis's estimated end [s], once seen to have ended (or when it was reset).
        credible: its diagnosis is an actuator fault's signature (a known kind that explains its residual).
        longest_flag: the longest flag episode since the latch [s] (the agent's own evidence).
        onset_earliest, onset_latest: the onsets its diagnosis cannot tell apart from ``onset`` [s], when known (the
            earliest ``-inf`` when its samples do not bound it from below).
    """

    module: int
    detection_time: float
    onset: float | None = None
    end: float | None = None
    longest_flag: float = 0.0
    credible: bool = False
    onset_earliest: float | None = None
    onset_latest: float | None = None

    def onset_interval(self) -> tuple[float, float] | None:
        """``[earliest, latest]`` of the onset [s]: its diagnosis's interval, the estimate alone when it has none."""
        if self.onset is None:
            return None
        lo = self.onset if self.onset_earliest is None else min(self.onset_earliest, self.onset)
        hi = self.onset if self.onset_latest is None else max(self.onset_latest, self.onset)
        return lo, hi


@dataclass(frozen=True)
class AttributionRule:
    """The rule's constants (the module docstring says what each does).

    Attributes:
        window: how soon after another fault's end a flag may still be its consequence [s].
        onset_tolerance: how far before the other's a credible consequential onset may be estimated [s].
        credible_fit: the share of its residual a diagnosis must explain for its onset to count.
        own_evidence: an alarm with a flag episode this long is primary [s].
        reach: hops along the chain within which modules are coupled; ``None``: the whole chain.
        own_onset: a credible alarm whose onset interval meets none of the other's transitions is primary
            (condition 3); ``False``: the rule before issue 21, which looked only at an onset before the other's.
    """

    window: float = 0.5
    onset_tolerance: float = 0.1
    credible_fit: float = 0.9
    own_evidence: float = 1.0
    reach: int | None = None
    own_onset: bool = True

    def alarm(self, module: int, detection_time: float, diagnosis: Any = None, longest_flag: float = 0.0) -> Alarm:
        """The :class:`Alarm` of a latched fault and its diagnosis (a ``DiagnosisMsg``, the core's ``Diagnosis``,
        or none yet)."""
        d = diagnosis
        if d is None:
            return Alarm(module, detection_time, longest_flag=longest_flag)
        return Alarm(
            module,
            detection_time,
            onset=d.onset,
            end=d.end if d.ended else None,
            longest_flag=longest_flag,
            credible=d.kind != "unknown" and d.explained >= self.credible_fit,
            **_onset_bounds(getattr(d, "onset_earliest", None), getattr(d, "onset_latest", None)),
        )

    def coupled(self, chain: Sequence[int] | None) -> Callable[[int, int], bool]:
        """Who neighbours whom, from the chain base first (``None``: not known, all are)."""
        if chain is None:
            return lambda i, j: True
        where = {m: k for k, m in enumerate(chain)}

        def coupled(i: int, j: int) -> bool:
            if i not in where or j not in where:
                return False
            return self.reach is None or abs(where[i] - where[j]) <= self.reach

        return coupled


def _onset_bounds(lo: float | None, hi: float | None) -> dict[str, float | None]:
    """A diagnosis's onset interval as the alarm keeps it: a latest without an earliest is unbounded below (``-inf``);
    neither (an agent before issue 21): none."""
    if hi is None or not math.isfinite(hi):
        return {"onset_earliest": None, "onset_latest": None}
    earliest = -math.inf if lo is None or not math.isfinite(lo) else float(lo)
    return {"onset_earliest": earliest, "onset_latest": float(hi)}


def _first(a: Alarm) -> tuple[float, float, int]:
    return (a.detection_time, a.onset if a.onset is not None else a.detection_time, a.module)


def attribute(
    alarms: Sequence[Alarm],
    rule: AttributionRule = AttributionRule(),
    chain: Sequence[int] | None = None,
    past: Sequence[Alarm] = (),
) -> dict[int, int | None]:
    """Each alarm's module mapped to the module it is consequential of, or ``None`` when it is primary.

    Args:
        alarms: the latched faults, one per module.
        rule: the rule's constants.
        chain: the modules plugged, base first; ``None`` when no topology is known.
        past: earlier faults that no longer latch (reset, or followed by a new latch of their module), with their
            ends: sources still, when primary, for the alarms that followed them, never attributed themselves.
            A module's fault is never the consequence of its own earlier one.
    """
    coupled = rule.coupled(chain)
    out: dict[int, int | None] = {}
    earlier: list[tuple[Alarm, int | None]] = []
    everything = [(a, False) for a in past] + [(a, True) for a in alarms]
    for j, latched in sorted(everything, key=lambda x: _first(x[0])):
        of: int | None = None
        if j.longest_flag < rule.own_evidence:
            for i, i_of in reversed(earlier):  # the latest primary before j first
                if i_of is None and i.module != j.module and coupled(i.module, j.module) and _follows(j, i, rule):
                    of = i.module
                    break
        earlier.append((j, of))
        if latched:
            out[j.module] = of
    return out


def _follows(j: Alarm, i: Alarm, rule: AttributionRule) -> bool:
    """Whether ``j``'s flag rose while ``i``'s fault went on (or just after its end), its onset not before."""
    jo, io = j.onset, i.onset
    if j.detection_time == i.detection_time:
        # flagged at the same sample: only a later onset tells which came first
        return jo is not None and io is not None and jo > io
    if j.detection_time < i.detection_time:
        return False
    if i.end is not None and j.detection_time - i.end > rule.window:
        return False
    if not j.credible or jo is None or io is None:
        return True
    if jo < io - rule.onset_tolerance:
        return False
    return not rule.own_onset or _meets_transition(j, i, rule)


def _meets_transition(j: Alarm, i: Alarm, rule: AttributionRule) -> bool:
    """Whether ``j``'s onset interval meets ``i``'s onset interval or its end (widened by the rule's tolerances).
    An interval unbounded below meets none: its samples say it began before its onset window, seconds before its
    flag, no jolt's way."""
    j_lo, j_hi = j.onset_interval() or (math.nan, math.nan)
    i_lo, i_hi = i.onset_interval() or (math.nan, math.nan)
    if j_lo == -math.inf:
        return False
    tol = rule.onset_tolerance
    if j_lo <= i_hi + tol and j_hi >= i_lo - tol:
        return True
    return i.end is not None and j_lo <= i.end + rule.window and j_hi >= i.end - tol
