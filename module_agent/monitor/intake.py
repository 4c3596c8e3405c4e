"""A module's samples as they come in: their order, what was refused and why, what went missing, how late.

One job of :class:`~module_agent.monitor.ModuleMonitor`: the counts behind its health (``samples``, ``missed``,
``rejected``, ``lag``, ``missed_recent``) and the WARN they make. Nothing here steps the detector.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["LAG_WARN", "MISSED_WARN", "REJECT_KINDS", "SampleIntake"]

# WARN when a sample is handled more than this long after its publisher stamped it [s]: far above loopback's
# transport (~1 ms) and a busy moment's queue (tens of ms), half the default stale timeout
LAG_WARN = 0.5
# WARN when more than this share of the samples due since the last report never arrived (seq gaps): a few lost on
# a busy network are not an alarm, a steady loss is
MISSED_WARN = 0.01

# every kind of refused sample the agent counts
REJECT_KINDS = ("not_msgpack", "malformed", "non_finite", "out_of_range", "out_of_order", "duplicate")


@dataclass
class SampleIntake:
    """The counts of one module's samples: all told, and since the last health report (``*_since_report``)."""

    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, 0))
    samples: int = 0  # accepted
    missed: int = 0  # seq numbers skipped between accepted samples
    last_seq: int | None = None
    last_t: float | None = None  # the last accepted sample's time [s]
    last_rx: float | None = None  # when it was received (the caller's clock) [s]
    last_reject: str = ""  # "kind: detail" of the last refused sample
    rejected_since_report: int = 0
    # the largest lag behind the publisher's timestamps [s] (None: no stamped sample), samples accepted and seq
    # numbers skipped
    lag_max: float | None = None
    accepted_since_report: int = 0
    missed_since_report: int = 0

    def reject(self, kind: str, detail: str, count: int = 1) -> None:
        """``count`` samples refused as ``kind``."""
        self.rejected[kind] = self.rejected.get(kind, 0) + count
        self.rejected_since_report += count
        self.last_reject = f"{kind}: {detail}"

    def out_of_order(self, seq: int) -> tuple[str, str] | None:
        """Why a sample numbered ``seq`` cannot follow the last accepted one (``None``: it can)."""
        last = self.last_seq
        if last is not None:
            if seq == last:
                return "duplicate", f"seq {seq} again"
            if seq < last:
                return "out_of_order", f"seq {seq} after {last}"
        return None

    def accept(self, t: float, seq: int, lag: float | None, now: float) -> None:
        """A sample accepted: sample time ``t`` [s], received at ``now`` [s], ``lag`` [s] after its stamp."""
        self.samples += 1
        self.accepted_since_report += 1
        last = self.last_seq
        if last is not None and seq != last + 1:
            # a gap in seq: samples lost on the way, refused, or never sent
            self.missed += seq - last - 1
            self.missed_since_report += seq - last - 1
        if lag is not None and (self.lag_max is None or lag > self.lag_max):
            self.lag_max = lag if lag > 0.0 else 0.0  # a clock a little ahead of the publisher's: no lag
        self.last_t, self.last_seq, self.last_rx = t, seq, now

    def behind(self) -> str:
        """What says the agent does not keep up since the last report (empty when it does)."""
        out = []
        if self.lag_max is not None and self.lag_max > LAG_WARN:
            out.append(f"behind its samples by {self.lag_max:.2f} s")
        due = self.accepted_since_report + self.missed_since_report
        if due and self.missed_since_report > MISSED_WARN * due:
            out.append(f"{self.missed_since_report} of {due} samples missed")
        return "; ".join(out)

    def reported(self) -> None:
        """A health report went out: the counts since the last one start again."""
        self.rejected_since_report = 0
        self.lag_max = None
        self.accepted_since_report = self.missed_since_report = 0
