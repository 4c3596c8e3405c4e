"""A module agent's logic, without the transport: decode, validate, detect, latch, report health.

The service (:mod:`module_agent.service`) feeds it payloads and the wall clock; nothing
here reads a clock or touches Zenoh, so tests drive it directly.

Health levels (ROS ``diagnostic_msgs``): ERROR while a fault is latched; STALE when no
sample arrived for ``stale_timeout``; WARN when samples were rejected since the last
report; OK otherwise. The detector's state is ``converging`` (before ``t_c``),
``monitoring`` or ``fault``. A flagged fault stays latched, with its detection time,
until :meth:`ModuleMonitor.reset`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mrr_contract.errors import NonFiniteSampleError, SampleError, SampleOrderError
from mrr_contract.wire import DetectorState, HealthMsg, Level, WireError, decode_sample_fields, encode_residual

from .core import Detector

__all__ = ["ModuleMonitor", "REJECT_KINDS"]

# every kind of refused sample the agent counts
REJECT_KINDS = ("not_msgpack", "malformed", "non_finite", "out_of_range", "out_of_order", "duplicate")


@dataclass
class ModuleMonitor:
    """One module's detector behind the wire.

    Args:
        module: module id.
        detector: the module's detector (any :class:`~module_agent.core.Detector`).
        stale_timeout: seconds without an accepted sample before STALE [s].
    """

    module: int
    detector: Detector
    stale_timeout: float = 1.0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, 0))
    samples: int = 0
    missed: int = 0
    last_seq: int | None = None
    last_rx: float | None = None
    last_t: float | None = None
    fault_latched: bool = False
    detection_time: float | None = None
    _rejected_since_report: int = 0
    last_reject: str = ""

    def on_payload(self, payload: bytes, now: float) -> bytes | None:
        """Process one payload received at wall time ``now``; the encoded residual, or ``None`` if refused."""
        try:
            t, seq, _q, qd, tau_cmd, tau_s = decode_sample_fields(payload)
        except WireError as exc:
            self._reject(exc.kind, exc.detail)
            return None
        if self.last_seq is not None:
            if seq == self.last_seq:
                self._reject("duplicate", f"seq {seq} again")
                return None
            if seq < self.last_seq:
                self._reject("out_of_order", f"seq {seq} after {self.last_seq}")
                return None
        det = self.detector
        try:
            flag = det.step(t, qd, tau_s, tau_cmd)
        except SampleOrderError as exc:
            self._reject("out_of_order", str(exc))
            return None
        except NonFiniteSampleError as exc:
            self._reject("non_finite", str(exc))
            return None
        except SampleError as exc:  # beyond max_abs_input, or a state that would turn non-finite
            self._reject("out_of_range", str(exc))
            return None
        self.samples += 1
        if self.last_seq is not None:
            # a gap in seq: samples lost on the way, refused, or never sent
            self.missed += seq - self.last_seq - 1
        self.last_t = t
        self.last_seq = seq
        self.last_rx = now
        if flag and not self.fault_latched:
            self.fault_latched = True
            self.detection_time = t
        return encode_residual(self.module, t, seq, det.e, det.threshold, flag, det.tau_f, det.tau_f_hat, det.theta_hat)

    def _reject(self, kind: str, detail: str) -> None:
        self.rejected[kind] += 1
        self._rejected_since_report += 1
        self.last_reject = f"{kind}: {detail}"

    def reset(self) -> None:
        """Clear the latched fault (the detector keeps its adapted estimate)."""
        self.fault_latched = False
        self.detection_time = None

    @property
    def state(self) -> DetectorState:
        if self.fault_latched:
            return "fault"
        return "converging" if self.detector.converging else "monitoring"

    def level(self, now: float) -> Level:
        """Current level; ERROR outranks STALE, which outranks WARN."""
        if self.fault_latched:
            return Level.ERROR
        if self.last_rx is None or now - self.last_rx > self.stale_timeout:
            return Level.STALE
        if self._rejected_since_report:
            return Level.WARN
        return Level.OK

    def health(self, now: float, stamp: float) -> HealthMsg:
        """The health report at wall time ``now`` (``stamp`` is what the message carries)."""
        level = self.level(now)
        if level == Level.ERROR:
            text = f"fault flagged at t={self.detection_time:.3f} s"
        elif level == Level.STALE:
            text = "no samples yet" if self.last_rx is None else f"no sample for {now - self.last_rx:.1f} s"
        elif level == Level.WARN:
            text = f"{self._rejected_since_report} sample(s) rejected; last: {self.last_reject}"
        else:
            text = self.state
        msg = HealthMsg(
            module=self.module,
            level=int(level),
            state=self.state,
            message=text,
            stamp=stamp,
            last_t=self.last_t,
            fault_latched=self.fault_latched,
            detection_time=self.detection_time,
            samples=self.samples,
            missed=self.missed,
            rejected=dict(self.rejected),
        )
        return msg

    def reported(self) -> None:
        """A health report went out: WARN for rejects lasts one report period."""
        self._rejected_since_report = 0
