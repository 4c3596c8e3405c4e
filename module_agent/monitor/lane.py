"""The monitor's compiled lane: its usual samples in one numba call, the monitor's fields in one record meanwhile.

With numba and a :class:`~module_agent.core.FaultDetector`, :func:`module_agent._kernels.lane_step` takes the
usual sample (decoding, the checks, the detector, the ring or the rows after a flag, the flag episodes, the
residual window) exactly as the pure path would. While it does, the detector's state sits in a ``(LANE_ROWS,
C_LEN)`` array and the monitor's fields in one :data:`~module_agent.kernel_layout.MONITOR_RECORD`, which both the
kernel and :meth:`CompiledLane.enter` / :meth:`CompiledLane.leave` read and write by field name. Every other
sample, and every method that reads the state, takes it back first (:meth:`leave`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrr_contract.wire import encode_residual

from .. import compiled
from ..core import FaultDetector
from ..kernel_layout import (
    BATCH_COLUMNS,
    C_LEN,
    L_CONST,
    L_STATE,
    LANE_FORM,
    LANE_ROWS,
    MONITOR_RECORD,
    S_LEN,
    batch_bytes,
    residual_view,
)
from .batching import ResidualBatch
from .diagnosis_schedule import RING, DiagnosisSchedule
from .intake import SampleIntake
from .latch import FaultLatch
from .thinning import ResidualThinning

__all__ = ["CompiledLane", "LANE_MISSES", "LANE_PAUSE"]

F64 = NDArray[np.float64]

# samples in a row not in the lane's form (each a trip to the lane and back) before it sits out LANE_PAUSE
LANE_MISSES = 3
LANE_PAUSE = 1000


class CompiledLane:
    """One monitor's lane: the kernel, its arrays, and whether it holds the state now (``active``)."""

    def __init__(
        self,
        det: FaultDetector,
        residual_every: int,
        kernel: Any,
        schedule: DiagnosisSchedule,
        module: int = 0,
        residual_batch: int = 1,
    ) -> None:
        self.kernel = kernel
        schedule.ring = np.zeros((RING, 5))  # the lane writes it too
        # what stays as it is: the detector's constants, residual_every, the threshold's kind and t_c
        self.L = np.zeros((LANE_ROWS, C_LEN))
        self.L[L_CONST] = compiled.constants(det)
        self.record: NDArray[np.void] = np.zeros(1, dtype=MONITOR_RECORD)
        self.record_bytes = self.record.view(np.uint8)  # what the kernel takes (it reads them as the record)
        self.residual_row = residual_view(self.record)
        m = self.record[0]
        m["every"] = residual_every
        m["dead_zone"], m["t_c"] = det.thresholds.mode == "dead_zone", det.thresholds.t_c
        # batching: the residuals held (one row each, the best_* fields' order) and the buffer a batch is encoded in
        m["module"], m["batch_size"] = module, residual_batch if residual_batch > 1 else 0
        rows = residual_batch if residual_batch > 1 else 0
        self.batch = np.zeros((rows, BATCH_COLUMNS))
        self.buf = np.zeros(batch_bytes(rows) if rows else 0, dtype=np.uint8)
        self.active = False
        self.converging = False  # whether the detector was converging at the lane's last sample
        # samples in a row not in its form, and the samples it is to sit out
        self.misses = 0
        self.pause = 0

    def best(self, module: int) -> tuple[Any, ...]:
        """``encode_residual``'s arguments for the record's ``best_*`` fields (one read of the row)."""
        t, seq, e, thr, tau_f, tau_f_hat, *theta, flag = self.residual_row.tolist()
        return (module, t, int(seq), e, thr, flag != 0.0, tau_f, tau_f_hat, tuple(theta))

    def residual(self, module: int) -> bytes:
        """The residual the last step made due, encoded."""
        return encode_residual(*self.best(module))

    def encoded_batch(self) -> bytes:
        """The batch of residuals the last step made due, as the kernel encoded it."""
        return self.buf[: int(self.record[0]["out_n"])].tobytes()

    def refused(self, code: int) -> None:
        """The lane gave the sample to the pure path (``code``): after LANE_MISSES in a row not in its form it
        sits out the next LANE_PAUSE (a publisher of ints for floats, or float32, would pay the trip each time)."""
        self.misses = self.misses + 1 if code == LANE_FORM else 0
        if self.misses >= LANE_MISSES:
            self.pause, self.misses = LANE_PAUSE, 0

    def enter(
        self,
        det: FaultDetector,
        intake: SampleIntake,
        latch: FaultLatch,
        schedule: DiagnosisSchedule,
        thinning: ResidualThinning,
        batch: ResidualBatch | None = None,
    ) -> bool:
        """The pure path's state onto the lane; whether it took it (not with a seq past 2**53)."""
        if intake.last_seq is not None and intake.last_seq >= 2**53:
            return False
        self.L[L_STATE, :S_LEN] = compiled.state_row(det)
        m = self.record[0]
        m["cur"] = L_STATE
        m["seq"] = -1 if intake.last_seq is None else intake.last_seq
        m["t"] = math.nan if intake.last_t is None else intake.last_t
        m["accepted_since"], m["missed_since"] = intake.accepted_since_report, intake.missed_since_report
        m["missed"], m["lag"] = intake.missed, math.nan if intake.lag_max is None else intake.lag_max
        m["ring_n"], m["since_n"], m["watch_until"] = schedule.ring_n, schedule.since_n, schedule.watch_until
        m["window_n"], m["peak"], m["last_flag"] = thinning.window_n, thinning.peak, thinning.last_flag
        if thinning.best is not None:
            _module, t, seq, e, thr, flag, tau_f, tau_f_hat, theta = thinning.best
            m["best_t"], m["best_seq"], m["best_e"], m["best_threshold"] = t, seq, e, thr
            m["best_flag"], m["best_tau_f"], m["best_tau_f_hat"], m["best_theta"] = flag, tau_f, tau_f_hat, theta
        if batch is not None:
            # the residuals the pure path held, in the lane's rows (t, seq, e, threshold, tau_f, tau_f_hat, theta,
            # flag)
            for k, (t, seq, e, thr, flag, tau_f, tau_f_hat, theta) in enumerate(batch.rows):
                self.batch[k] = (t, seq, e, thr, tau_f, tau_f_hat, *theta, 1.0 if flag else 0.0)
            m["batch_n"], m["last_flag"] = len(batch.rows), batch.last_flag
        m["latched"] = latch.latched
        m["last_flag_t"] = math.nan if latch.last_flag_t is None else latch.last_flag_t
        m["episode_start"], m["longest_flag"] = latch.episode_start, latch.longest_flag
        self.converging = det.converging
        self.active = True
        return True

    def leave(
        self,
        module: int,
        det: FaultDetector,
        intake: SampleIntake,
        latch: FaultLatch,
        schedule: DiagnosisSchedule,
        thinning: ResidualThinning,
        batch: ResidualBatch | None = None,
    ) -> None:
        """The state back from the lane, as the pure path would have left it (nothing when it holds none)."""
        if not self.active:
            return
        self.active = False
        m = self.record[0]
        compiled.set_state_row(det, self.L[int(m["cur"]), :S_LEN])
        intake.last_seq = None if m["seq"] < 0 else int(m["seq"])
        intake.last_t = None if math.isnan(m["t"]) else float(m["t"])
        intake.accepted_since_report, intake.missed_since_report = int(m["accepted_since"]), int(m["missed_since"])
        intake.missed = int(m["missed"])
        intake.lag_max = None if math.isnan(m["lag"]) else float(m["lag"])
        schedule.ring_n, schedule.since_n = int(m["ring_n"]), int(m["since_n"])
        thinning.window_n, thinning.peak, thinning.last_flag = (
            int(m["window_n"]),
            float(m["peak"]),
            bool(m["last_flag"]),
        )
        thinning.best = self.best(module) if thinning.window_n else None
        if batch is not None:
            held = self.batch[: int(m["batch_n"])].tolist()
            batch.rows = [
                (t, int(seq), e, thr, flag != 0.0, tf, tfh, tuple(th)) for t, seq, e, thr, tf, tfh, *th, flag in held
            ]
            batch.last_flag = bool(m["last_flag"])
        latch.last_flag_t = None if math.isnan(m["last_flag_t"]) else float(m["last_flag_t"])
        latch.episode_start, latch.longest_flag = float(m["episode_start"]), float(m["longest_flag"])
