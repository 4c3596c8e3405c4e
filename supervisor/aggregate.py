"""The supervisor's logic, in the manner of ROS ``diagnostic_aggregator``; clocks are passed in.

It tracks which agents are present (liveliness), their last health, and which modules
are expected. The aggregate level is the worst child's: an expected module that is
missing is an ERROR, a module removed on purpose is not; a present agent whose health
stopped arriving for ``stale_timeout`` is STALE. Every change worth remembering comes
back as an event: joined, left, missing, fault, stale, recovered, removed, reset.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from mrr_contract.wire import HealthMsg, Level, ModuleView, SupervisorHealth

__all__ = ["Aggregator", "PendingEvent"]


@dataclass(frozen=True)
class PendingEvent:
    """An event to record: what happened to which module (the history adds seq and stamp)."""

    kind: str
    module: int
    detail: str = ""
    detection_time: float | None = None


@dataclass
class _Module:
    present: bool = False
    expected: bool = False
    removed: bool = False
    health: HealthMsg | None = None
    last_seen: float | None = None  # supervisor clock of the last health
    stale: bool = False


@dataclass
class Aggregator:
    """Aggregated health of one robot.

    Args:
        robot: robot name.
        expected: module ids that must be there.
        stale_timeout: seconds without health from a present agent before STALE [s].
    """

    robot: str
    expected: Iterable[int] = ()
    stale_timeout: float = 1.0
    modules: dict[int, _Module] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for m in self.expected:
            self.modules[m] = _Module(expected=True)

    def _get(self, module: int) -> _Module:
        return self.modules.setdefault(module, _Module())

    def joined(self, module: int, now: float) -> list[PendingEvent]:
        """An agent's liveliness token appeared."""
        m = self._get(module)
        if m.present:
            return []
        m.present, m.removed, m.stale, m.last_seen = True, False, False, now
        return [PendingEvent("joined", module)]

    def left(self, module: int, now: float) -> list[PendingEvent]:
        """An agent's token went away (it stopped, crashed or was cut off)."""
        m = self._get(module)
        if not m.present:
            return []
        m.present = False
        m.health = None  # a restarted agent starts afresh (no false "reset" from its first report)
        m.stale = False
        detail = "expected module lost" if m.expected and not m.removed else "agent gone"
        return [PendingEvent("left", module, detail)]

    def removed(self, module: int) -> list[PendingEvent]:
        """The module was unplugged on purpose: its absence is no error."""
        m = self._get(module)
        m.removed = True
        return [PendingEvent("removed", module)]

    def health(self, msg: HealthMsg, now: float) -> list[PendingEvent]:
        """A health report from an agent."""
        m = self._get(msg.module)
        events: list[PendingEvent] = []
        was = m.health
        if not m.present:
            # presence is the liveliness token's alone: a heartbeat handled after the token went (the
            # callbacks run on different threads) or before it came must not resurrect the module
            return events
        if m.stale:
            m.stale = False
            events.append(PendingEvent("recovered", msg.module, "health again"))
        if msg.fault_latched and not (
            was is not None and was.fault_latched and was.detection_time == msg.detection_time
        ):
            events.append(PendingEvent("fault", msg.module, msg.message, msg.detection_time))
        if was is not None and was.fault_latched and not msg.fault_latched:
            events.append(PendingEvent("reset", msg.module, "latched fault cleared"))
        if msg.level == Level.STALE and (was is None or was.level != Level.STALE) and msg.samples > 0:
            events.append(PendingEvent("stale", msg.module, msg.message))
        elif was is not None and was.level == Level.STALE and msg.level != Level.STALE and was.samples > 0:
            events.append(PendingEvent("recovered", msg.module, "samples again"))
        m.health, m.last_seen = msg, now
        return events

    def tick(self, now: float) -> list[PendingEvent]:
        """Time passes: present agents silent for ``stale_timeout`` go STALE."""
        events = []
        for mid, m in sorted(self.modules.items()):
            if m.present and not m.stale and m.last_seen is not None and now - m.last_seen > self.stale_timeout:
                m.stale = True
                events.append(PendingEvent("stale", mid, f"no health for {now - m.last_seen:.1f} s"))
        return events

    def view(self, module: int, now: float) -> ModuleView:
        m = self.modules[module]
        h = m.health
        if m.removed:
            # unplugged on purpose: whatever its agent still says, no error
            level, state, text = Level.OK, "removed", "unplugged on purpose"
        elif not m.present:
            missing_is_error = m.expected and not m.removed
            level = Level.ERROR if missing_is_error else Level.OK
            text = "expected module missing" if missing_is_error else ("removed" if m.removed else "gone")
            state = "missing" if missing_is_error else ("removed" if m.removed else "gone")
        elif m.stale or h is None:
            level, state = Level.STALE, (h.state if h else "unknown")
            text = "no health yet" if h is None else f"no health for {now - (m.last_seen or now):.1f} s"
        else:
            level, state, text = Level(min(max(h.level, 0), 3)), h.state, h.message
        return ModuleView(
            module=module,
            level=int(level),
            state=state,
            message=text,
            present=m.present,
            expected=m.expected,
            fault_latched=bool(h.fault_latched) if h else False,
            detection_time=h.detection_time if h else None,
            last_seen=m.last_seen,
        )

    def snapshot(self, now: float, stamp: float) -> SupervisorHealth:
        """The aggregate: worst child wins (modules removed on purpose and gone ones count as OK)."""
        views = [self.view(mid, now) for mid in sorted(self.modules)]
        level = max((v.level for v in views), default=int(Level.OK))
        worst = [v for v in views if v.level == level and level != Level.OK]
        text = "all OK" if not worst else "; ".join(f"module {v.module}: {v.message}" for v in worst)
        return SupervisorHealth(robot=self.robot, level=level, message=text, stamp=stamp, modules=views)
