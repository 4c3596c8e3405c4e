"""A module's latched fault and its flag episodes.

One job of :class:`~module_agent.monitor.ModuleMonitor`: the first flag latches the fault with its detection time
and it stays latched until a reset; while latched, flags less than :data:`FLAG_GAP` apart are one episode, and the
longest episode is the module's own evidence (the supervisor's primary/consequential attribution reads it).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core import FLAG_GAP

__all__ = ["FLAG_GAP", "FaultLatch"]


@dataclass
class FaultLatch:
    """Latched or not, since when, and the flag episodes since."""

    latched: bool = False
    detection_time: float | None = None  # the latching sample's time [s]
    last_flag_t: float | None = None  # the last flagged sample's time [s]
    longest_flag: float = 0.0  # the longest episode so far [s]
    episode_start: float = 0.0  # the current episode's first flagged sample [s]

    def flag(self, t: float) -> bool:
        """A flagged sample at ``t`` [s]; whether it latched the fault (the first flag since a reset)."""
        if not self.latched:
            self.latched, self.detection_time = True, t
            self.last_flag_t, self.episode_start, self.longest_flag = t, t, 0.0
            return True
        if self.last_flag_t is None or t - self.last_flag_t > FLAG_GAP:
            self.episode_start = t  # a new episode (or the first since a checkpoint without one)
        else:
            self.longest_flag = max(self.longest_flag, t - self.episode_start)
        self.last_flag_t = t
        return False

    def restore(self, latched: bool, detection_time: float | None, last_flag_t: float | None, longest: float) -> None:
        """A latch resumed from a checkpoint; the episode in progress is taken to start at its last flag."""
        self.latched, self.detection_time = latched, detection_time if latched else None
        self.last_flag_t, self.longest_flag = (last_flag_t, longest) if latched else (None, 0.0)
        self.episode_start = last_flag_t if last_flag_t is not None else 0.0

    def reset(self) -> None:
        """The fault cleared."""
        self.latched, self.detection_time = False, None
        self.last_flag_t, self.longest_flag = None, 0.0
