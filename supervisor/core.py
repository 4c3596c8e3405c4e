"""The supervisor's rules, in the manner of ROS ``diagnostic_aggregator``, fed with messages and the clock.

No transport and no clock here: :mod:`supervisor.service` hands each message over with two
times, ``now`` (a monotonic clock, for timeouts [s]) and ``stamp`` (the wall clock the events
and replies carry [s since epoch]), and publishes what comes back. The rules:

- **Presence** is the agents' liveliness tokens' alone: a token's PUT is ``joined``, its
  DELETE ``left``. A health report from a module whose token is not there changes nothing
  (the callbacks run on separate threads, so a last heartbeat can arrive after the DELETE).
- **Aggregation** (:func:`aggregate`): each module's level is its agent's; the robot's is the worst
  module's, but as ``diagnostic_aggregator`` has it, STALE only when every module that counts is STALE,
  and ERROR when some are STALE and others not: a silent module never hides a latched fault. The
  message names every module that is not OK, errors first, then the stale, then warnings.
  An expected module without an agent is an ERROR (``missing``); a module unplugged on purpose
  (the topology's ``unplugged``) is OK whatever its agent last said, and counts for nothing, as does a
  gone one that was never expected; a present agent silent for ``stale_timeout`` is STALE (``stale``,
  then ``recovered`` when it speaks again).
- **Missing check**: once, ``2 * stale_timeout`` after the liveliness subscriber is declared
  (:meth:`Supervisor.watching`; by then its history is in), every expected module still without
  an agent is recorded ``missing``.
- **Faults** are recorded once per (module, detection time): an agent that reports its latched
  fault again (after a supervisor restart, or a reconnection) adds nothing. A latched fault
  flagged while no supervisor ran reaches the history when one comes back, with its original
  detection time (reconciliation); ``reset`` when a latched fault is cleared.
- **Primary or consequential** (:mod:`supervisor.attribution`): every latched fault is
  attributed anew on each health, token and topology message. A consequential alarm is WARN,
  "consequential of module i", a primary one ERROR; the ``fault`` event carries the role it had
  when recorded, a later change is a ``primary`` or ``consequential`` event. A module's last alarm
  is remembered after a reset, so a fault reset on the primary does not promote its consequences.
- **Diagnosis**: a latched fault's diagnosis (from its agent's health) is recorded once as a
  ``diagnosis`` event, and once more if the fault is later seen to have ended.
- **Bad messages** are counted by kind (``health``, ``topology``, ``events_query``), reported
  in the aggregated health, and never change the view.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Collection, Iterable
from dataclasses import dataclass

from mrr_contract.wire import (
    DiagnosisMsg,
    EventKind,
    EventList,
    EventMsg,
    EventsRequest,
    HealthMsg,
    Keys,
    Level,
    ModuleState,
    ModuleView,
    SupervisorHealth,
    TopologyMsg,
    WireError,
    decode,
    decode_request,
    describe_diagnosis,
)

from .attribution import Alarm, AttributionRule, attribute
from .history import EventHistory

__all__ = ["REJECT_KINDS", "Supervisor", "aggregate"]

# the messages the supervisor may refuse, counted under these names
REJECT_KINDS = ("health", "topology", "events_query")
# earlier faults kept per module as sources of the alarms that followed them
PAST_KEPT = 8
# the events a restarted supervisor rebuilds its faults from (the history's other events are not read again)
REMEMBERED_KINDS = ("fault", "diagnosis", "reset")
# the order in which the robot's message names the modules that are not OK: what needs acting on first
MESSAGE_ORDER = {Level.ERROR: 0, Level.STALE: 1, Level.WARN: 2}
# states of modules that are not part of the robot now (unplugged on purpose, or gone and never expected)
NOT_COUNTED: frozenset[ModuleState] = frozenset({"removed", "gone"})


def aggregate(views: Iterable[ModuleView]) -> tuple[Level, str]:
    """The robot's level and message from its modules' views, as ``diagnostic_aggregator``'s analyzers do.

    Worst child wins, except that STALE (3) wins only when every module that counts is STALE; a mix of
    STALE and others is ERROR, so that one silent module never hides another's latched fault. Modules
    unplugged on purpose or gone (and not expected) do not count. The message names every module that is
    not OK, ERROR first, then STALE, then WARN, each in module order.
    """
    counted = [v for v in views if v.state not in NOT_COUNTED]
    if not counted:
        return Level.OK, "all OK"
    levels = [Level(v.level) for v in counted]
    level = max(levels)
    if level == Level.STALE and any(lv != Level.STALE for lv in levels):
        level = Level.ERROR
    not_ok = sorted(
        (v for v in counted if v.level != Level.OK), key=lambda v: (MESSAGE_ORDER[Level(v.level)], v.module)
    )
    text = "all OK" if not not_ok else "; ".join(f"module {v.module}: {v.message}" for v in not_ok)
    return level, text


@dataclass
class _Module:
    present: bool = False
    expected: bool = False
    removed: bool = False
    health: HealthMsg | None = None
    last_seen: float | None = None  # ``now`` of the last health
    stale: bool = False


@dataclass(frozen=True)
class _Event:
    kind: EventKind
    module: int
    detail: str = ""
    detection_time: float | None = None
    diagnosis: DiagnosisMsg | None = None
    consequential_of: int | None = None


class Supervisor:
    """Aggregated health, topology and event history of one robot.

    Args:
        keys: the robot's keys (health and token keys name their module).
        history: where events are recorded (``EventHistory(None)`` keeps them in memory only).
        expected: module ids that must be there.
        stale_timeout: seconds without health from a present agent before STALE [s].
        watching_since: ``now`` [s] when the agents' tokens are watched, if already (see :meth:`watching`).
        rule: the primary-or-consequential rule's constants.
    """

    def __init__(
        self,
        keys: Keys,
        history: EventHistory,
        expected: Iterable[int] = (),
        stale_timeout: float = 1.0,
        watching_since: float | None = None,
        rule: AttributionRule | None = None,
    ) -> None:
        self.keys = keys
        self.history = history
        self.stale_timeout = stale_timeout
        self.modules: dict[int, _Module] = {m: _Module(expected=True) for m in expected}
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_KINDS, 0)
        self._missing_check_at: float | None = None
        self._unplugged: set[int] = set()
        self.rule = rule or AttributionRule()
        self._chain: list[int] | None = None
        self._alarms: dict[int, Alarm] = {}  # each module's last latched fault, kept after its reset
        self._past: dict[int, deque[Alarm]] = {}  # each module's earlier faults, still sources for their followers
        self._roles: dict[tuple[int, float], int | None] = {}  # (module, detection time) -> consequential of
        # the sample time the latest health (of any module) reported [s]: the latest, not the largest, so that a
        # simulator started again from t = 0 does not leave the events in its old run's future
        self._newest_t: float | None = None
        self._remember_from_history()
        if watching_since is not None:
            self.watching(watching_since)

    def watching(self, now: float) -> None:
        """The agents' tokens are watched from ``now`` [s]: the missing check is due ``2 * stale_timeout`` later."""
        self._missing_check_at = now + 2.0 * self.stale_timeout

    # ---------------------------------------------------------------- messages in
    def on_token(self, key: str, present: bool, now: float, stamp: float) -> list[EventMsg]:
        """An agent's liveliness token appeared (``present``) or went; other keys are ignored."""
        module = self.keys.module_of(key)
        if module is None:
            return []
        m = self._get(module)
        if present:
            if m.present:
                return []
            # unplugged stays unplugged until the topology has the module back: an agent that comes up late,
            # after its module's unplug, does not undo it
            m.present, m.stale, m.last_seen = True, False, now
            return self._record([_Event("joined", module)], stamp)
        if not m.present:
            return []
        m.present = False
        m.health = None  # a restarted agent starts afresh (no false "reset" from its first report)
        m.stale = False
        detail = "expected module lost" if m.expected and not m.removed else "agent gone"
        return self._record([_Event("left", module, detail)], stamp)

    def on_health(self, key: str, payload: bytes, now: float, stamp: float) -> list[EventMsg]:
        """A health report on ``key``; refused (and counted) unless it decodes and names the key's module."""
        try:
            msg = decode(HealthMsg, payload)
        except WireError:
            msg = None
        if msg is None or self.keys.module_of(key) != msg.module:
            self.rejected["health"] += 1
            return []
        m = self._get(msg.module)
        if not m.present:
            # presence is the liveliness token's alone: a heartbeat handled after the token went, or before it
            # came, must not resurrect the module
            return []
        was = m.health
        m.health, m.last_seen = msg, now
        if msg.last_t is not None:
            self._newest_t = msg.last_t
        new_fault = msg.fault_latched and not (
            was is not None and was.fault_latched and was.detection_time == msg.detection_time
        )
        if msg.fault_latched and msg.detection_time is not None:
            self._keep_alarm(self.rule.alarm(msg.module, msg.detection_time, msg.diagnosis, msg.longest_flag))
        elif msg.module in self._alarms and self._alarms[msg.module].end is None and msg.last_t is not None:
            # cleared (a reset, or an agent that came back without its latch): the fault ends there for the rule,
            # later flags are not its consequence
            self._alarms[msg.module] = dataclasses.replace(self._alarms[msg.module], end=msg.last_t)
        # a fault on record already (this supervisor restarted) takes its role from the history
        first_seen = new_fault and not self.history.has("fault", msg.module, msg.detection_time)
        roles = self._attribute(new={msg.module} if first_seen else set())
        events: list[_Event] = []
        if m.stale:
            m.stale = False
            events.append(_Event("recovered", msg.module, "health again"))
        if new_fault:
            of = self._role(msg.module)
            detail = msg.message if of is None else f"consequential of module {of}; {msg.message}"
            events.append(_Event("fault", msg.module, detail, msg.detection_time, msg.diagnosis, of))
        if (
            msg.fault_latched
            and msg.diagnosis is not None
            and (new_fault or was is None or was.diagnosis is None or was.diagnosis.ended != msg.diagnosis.ended)
        ):
            text = describe_diagnosis(msg.diagnosis, msg.detection_time)
            events.append(_Event("diagnosis", msg.module, text, msg.detection_time, msg.diagnosis))
        if was is not None and was.fault_latched and not msg.fault_latched:
            events.append(_Event("reset", msg.module, "latched fault cleared", was.detection_time))
        if msg.level == Level.STALE and (was is None or was.level != Level.STALE) and msg.samples > 0:
            events.append(_Event("stale", msg.module, msg.message))
        elif was is not None and was.level == Level.STALE and msg.level != Level.STALE and was.samples > 0:
            events.append(_Event("recovered", msg.module, "samples again"))
        return self._record(events + roles, stamp)

    def on_topology(self, payload: bytes, stamp: float) -> list[EventMsg]:
        """The bus (or a robot's driver) says which modules are plugged and which were unplugged on purpose."""
        try:
            msg = decode(TopologyMsg, payload)
        except WireError:
            self.rejected["topology"] += 1
            return []
        gone, back = set(msg.unplugged), set(msg.modules)
        self._chain = list(msg.modules)
        events = []
        for mid in sorted(gone - self._unplugged):
            self._get(mid).removed = True
            events.append(_Event("removed", mid))
        self._unplugged = (self._unplugged - back) | gone
        for mid in back:
            if mid in self.modules:
                self.modules[mid].removed = False
        return self._record(events + self._attribute(), stamp)

    def tick(self, now: float, stamp: float) -> list[EventMsg]:
        """Time passes: present agents silent for ``stale_timeout`` go STALE; the one missing check is due."""
        events = []
        for mid, m in sorted(self.modules.items()):
            if m.present and not m.stale and m.last_seen is not None and now - m.last_seen > self.stale_timeout:
                m.stale = True
                events.append(_Event("stale", mid, f"no health for {now - m.last_seen:.1f} s"))
        if self._missing_check_at is not None and now >= self._missing_check_at:
            # expected modules still without an agent once the liveliness history is in
            self._missing_check_at = None
            events += [
                _Event("missing", mid, "expected module has no agent")
                for mid, m in sorted(self.modules.items())
                if m.expected and not m.present
            ]
        return self._record(events, stamp)

    # ---------------------------------------------------------------- answers out
    def view(self, module: int, now: float) -> ModuleView:
        """One module as the supervisor sees it."""
        m = self.modules[module]
        h = m.health
        level: Level
        state: ModuleState
        if m.removed:
            # unplugged on purpose: whatever its agent still says, no error
            level, state, text = Level.OK, "removed", "unplugged on purpose"
        elif not m.present:
            level, state, text = (
                (Level.ERROR, "missing", "expected module missing") if m.expected else (Level.OK, "gone", "gone")
            )
        elif m.stale or h is None:
            level, state = Level.STALE, (h.state if h else "unknown")
            silent = now - (now if m.last_seen is None else m.last_seen)
            text = "no health yet" if h is None else f"no health for {silent:.1f} s"
        else:
            level, state, text = Level(h.level), h.state, h.message
        of = self._role(module) if h is not None and h.fault_latched and m.present and not m.removed else None
        if of is not None and level == Level.ERROR:
            level, text = Level.WARN, f"consequential of module {of}; {text}"
        return ModuleView(
            module=module,
            level=int(level),
            state=state,
            message=text,
            present=m.present,
            expected=m.expected,
            fault_latched=bool(h.fault_latched) if h else False,
            detection_time=h.detection_time if h else None,
            last_seen_age=None if m.last_seen is None else max(0.0, now - m.last_seen),
            diagnosis=h.diagnosis if h else None,
            consequential_of=of,
        )

    def health(self, now: float, stamp: float) -> SupervisorHealth:
        """The aggregate of every module's view (:func:`aggregate`: worst child wins, STALE only when all are)."""
        views = [self.view(mid, now) for mid in sorted(self.modules)]
        level, text = aggregate(views)
        if self.history.write_errors:
            text += f"; {self.history.write_errors} event(s) not written to disk"
        return SupervisorHealth(
            robot=self.keys.robot,
            level=int(level),
            message=text,
            stamp=stamp,
            modules=views,
            rejected={k: v for k, v in self.rejected.items() if v},
        )

    def events(self, payload: bytes | None) -> EventList:
        """The history (after ``since``, if the query asks); a bad query payload is counted and gets it all."""
        try:
            since = decode_request(EventsRequest, payload).since
        except WireError:
            self.rejected["events_query"] += 1
            since = 0
        return EventList(events=self.history.since(since))

    # ---------------------------------------------------------------- internals
    def _get(self, module: int) -> _Module:
        return self.modules.setdefault(module, _Module())

    def _remember_from_history(self) -> None:
        """Each module's last fault on record, with its diagnosed onset and end: after a restart the agents'
        reports come back one by one, and the first must not be attributed as if it were alone."""
        for e in self.history.loaded(REMEMBERED_KINDS):
            known = self._alarms.get(e.module)
            if e.detection_time is None:
                continue
            if e.kind == "fault" or (e.kind == "diagnosis" and known and known.detection_time == e.detection_time):
                self._keep_alarm(self.rule.alarm(e.module, e.detection_time, e.diagnosis))
            elif e.kind == "reset" and known and known.detection_time == e.detection_time and known.end is None:
                # cleared: its end is not on record, its flag is (later flags are not its consequence)
                self._alarms[e.module] = dataclasses.replace(known, end=e.detection_time)

    def _keep_alarm(self, alarm: Alarm) -> None:
        """``alarm`` is its module's fault now; the one it follows (another detection time) is kept as past.

        A fault reset on the primary, whose module flags again while its consequences still latch, must go on
        holding them: the new latch does not make them primary.
        """
        known = self._alarms.get(alarm.module)
        if known is not None and known.detection_time != alarm.detection_time:
            # cleared before the new latch, whether or not its clearing was seen
            ended = known if known.end is not None else dataclasses.replace(known, end=alarm.detection_time)
            past = self._past.setdefault(alarm.module, deque(maxlen=PAST_KEPT))
            past.append(ended)
        self._alarms[alarm.module] = alarm

    def _latched(self) -> dict[int, float]:
        """The modules whose agents report a latched fault now, with its detection time."""
        return {
            mid: m.health.detection_time
            for mid, m in self.modules.items()
            if m.present
            and not m.removed
            and m.health is not None
            and m.health.fault_latched
            and m.health.detection_time is not None
        }

    def _role(self, module: int) -> int | None:
        h = self.modules[module].health
        if h is None or h.detection_time is None:
            return None
        return self._roles.get((module, h.detection_time))

    def _attribute(self, new: Collection[int] = ()) -> list[_Event]:
        """Attribute every latched fault anew; an event for each that changed its role (``new`` ones' fault
        events carry theirs). A fault first seen again after a restart takes its role from the history."""
        latched = self._latched()
        past = [a for kept in self._past.values() for a in kept]
        roles = attribute(list(self._alarms.values()), self.rule, self._chain, past=past)
        events = []
        for mid, detected in sorted(latched.items()):
            of = roles.get(mid)
            key = (mid, detected)
            if key not in self._roles:
                recorded = self.history.role_of(mid, detected)
                if mid in new or recorded is None:
                    self._roles[key] = of
                    continue
                self._roles[key] = recorded[0]
            if self._roles[key] == of:
                continue
            self._roles[key] = of
            if of is None:
                detail = self._promotion(mid)
                events.append(_Event("primary", mid, detail, detected))
            else:
                events.append(_Event("consequential", mid, f"follows module {of}'s fault", detected, None, of))
        return events

    def _promotion(self, module: int) -> str:
        a = self._alarms[module]
        if a.longest_flag >= self.rule.own_evidence:
            return f"its own flag persisted: an episode of {a.longest_flag:.2f} s"
        return "no longer follows another module's fault"

    def _record(self, events: list[_Event], stamp: float) -> list[EventMsg]:
        out = []
        for ev in events:
            ended = ev.diagnosis.ended if ev.kind == "diagnosis" and ev.diagnosis else None
            if ev.kind in ("fault", "diagnosis") and self.history.has(ev.kind, ev.module, ev.detection_time, ended):
                # a latched fault (or its diagnosis) its agent reports again after a supervisor restart or a
                # reconnection: already on record with its original detection time
                continue
            out.append(
                self.history.record(
                    ev.kind,
                    ev.module,
                    stamp,
                    ev.detail,
                    ev.detection_time,
                    ev.diagnosis,
                    ev.consequential_of,
                    self._sample_time(ev.module),
                )
            )
        return out

    def _sample_time(self, module: int) -> float | None:
        """The robot's sample time for an event of ``module`` [s]: its agent's last sample, else the latest known."""
        m = self.modules.get(module)
        if m is not None and m.health is not None and m.health.last_t is not None:
            return m.health.last_t
        return self._newest_t
