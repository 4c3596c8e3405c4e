"""``mrr replay --samples LOG``: a recorded log's samples back onto Zenoh, as the module hardware would put them.

The log is a CSV sample log (``.csv``, ``.csv.gz``) or an MCAP recording (``.mcap``, ``mrr record``'s).
Each sample goes to ``<prefix>/<robot>/module/<id>/sample`` as a ``SampleMsg`` (msgpack, encoding
``application/msgpack``), through one publisher per module declared before the first; its ``seq``
is the recorded one (MCAP) or 1, 2, ... per module (CSV). The samples are paced by their time
``t``: sample ``k`` is due ``(t_k - t_0) / speed`` after the start, on an absolute schedule (no
drift); one that is due is put at once, and how far behind the schedule the replay fell is
reported at the end. Speed 0 is as fast as possible. A ``TopologyMsg`` of the replayed modules
goes to ``sim/topology`` at the start and every second, so the supervisor couples them as it
would a live chain's.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from numpy.typing import NDArray

from mrr_contract.logs import SampleLog, read_sample_log
from mrr_contract.runtime import service_logger, stop_on_signals
from mrr_contract.wire import Keys, SampleMsg, TopologyMsg, encode
from mrr_contract.zenoh_session import msgpack_encoding, open_session

__all__ = ["LATE", "ReplayPlan", "ReplayStats", "load_samples", "pace", "plan_replay", "run_replayer"]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# a sample put later than this after its due time counts as late [s]
LATE = 0.005
# a sample due within this is put now rather than slept for [s]
_SLACK = 0.0005
# the longest single sleep, so that a stop is seen quickly [s]
_NAP = 0.05


@dataclass(frozen=True)
class ReplayPlan:
    """The samples to replay, in time order (a tie keeps the log's order), with their ``seq``."""

    source: str
    t: F64
    module: I64
    q: F64
    qd: F64
    tau_cmd: F64
    tau_s: F64
    seq: I64

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def modules(self) -> list[int]:
        """The replayed module ids, in increasing order."""
        return [int(m) for m in np.unique(self.module)]

    def message(self, k: int) -> SampleMsg:
        """Sample ``k`` as the hardware would put it."""
        return SampleMsg(
            t=float(self.t[k]),
            seq=int(self.seq[k]),
            q=float(self.q[k]),
            qd=float(self.qd[k]),
            tau_cmd=float(self.tau_cmd[k]),
            tau_s=float(self.tau_s[k]),
        )


def load_samples(path: str | Path) -> tuple[SampleLog, I64 | None]:
    """The log's samples and, for an MCAP recording, each sample's recorded ``seq`` (``None`` for CSV).

    Raises:
        LogFormatError: as :func:`mrr_contract.logs.read_sample_log`.
    """
    if Path(path).name.lower().endswith((".mcap", ".mcap.part")):
        from mrr_contract.recording import read_mcap_recording  # noqa: PLC0415 - the mcap library for MCAP only

        rec = read_mcap_recording(path)
        return rec.samples, rec.seq
    return read_sample_log(path), None


def plan_replay(
    log: SampleLog,
    seq: I64 | None = None,
    modules: Sequence[int] | None = None,
    t_from: float | None = None,
    t_to: float | None = None,
) -> ReplayPlan:
    """The samples of ``modules`` (default: all) with ``t_from <= t <= t_to`` [s], in time order.

    ``seq``: each row's recorded ``seq``; without, 1, 2, ... per module over the replayed samples.

    Raises:
        ValueError: a module the log does not hold, or no sample in the window; the message says which.
    """
    present = log.module_ids
    if modules:
        missing = sorted(set(modules) - set(present))
        if missing:
            raise ValueError(f"module(s) {missing} not in {log.path}, which holds module(s) {present}")
    keep = np.ones(len(log), dtype=bool) if not modules else np.isin(log.module, list(modules))
    if t_from is not None:
        keep &= log.t >= t_from
    if t_to is not None:
        keep &= log.t <= t_to
    rows = np.flatnonzero(keep)
    if rows.size == 0:
        lo, hi = float(log.t.min()), float(log.t.max())
        window = " and ".join(
            s
            for s in (
                f"t >= {t_from:g} s" if t_from is not None else "",
                f"t <= {t_to:g} s" if t_to is not None else "",
            )
            if s
        )
        raise ValueError(f"no sample with {window or 'those bounds'}: {log.path} spans t = {lo:g} to {hi:g} s")
    rows = rows[np.argsort(log.t[rows], kind="stable")]
    module = log.module[rows]
    if seq is not None:
        seqs = seq[rows]
    else:
        seqs = np.zeros(rows.size, dtype=np.int64)
        for m in np.unique(module):
            at = np.flatnonzero(module == m)
            seqs[at] = np.arange(1, at.size + 1)
    return ReplayPlan(
        log.path, log.t[rows], module, log.q[rows], log.qd[rows], log.tau_cmd[rows], log.tau_s[rows], seqs
    )


@dataclass
class ReplayStats:
    """How a replay went: samples put, wall time [s], how far behind its schedule [s]."""

    published: int = 0
    wall: float = 0.0
    max_behind: float = 0.0
    max_behind_at: int = 0  # the sample that was furthest behind
    final_behind: float = 0.0
    late: int = 0  # samples put more than LATE after they were due
    interrupted: bool = False


def pace(
    times: NDArray[np.floating[Any]],
    speed: float,
    publish: Callable[[int], None],
    stop: threading.Event,
    tick: Callable[[int, float], None] | None = None,
    tick_period: float = 1.0,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> ReplayStats:
    """Call ``publish(k)`` for each sample ``k`` when due: ``(times[k] - times[0]) / speed`` [s] after the start.

    The schedule is absolute, so sleeping late never accumulates; a sample already due is put at
    once. ``speed`` 0: no waiting. ``tick(samples put, seconds since the start)`` runs every
    ``tick_period`` [s], also while waiting. Ends early, ``interrupted``, when ``stop`` is set.
    """
    stats = ReplayStats()
    n = int(times.size)
    if n == 0:
        return stats
    t0 = float(times[0])
    start = clock()
    next_tick = start + tick_period
    k = 0
    while k < n:
        if stop.is_set():
            stats.interrupted = True
            break
        now = clock()
        if now >= next_tick:
            if tick is not None:
                tick(k, now - start)
            # a tick per period; after a stall, the next one a period from now
            next_tick = next_tick + tick_period if now - next_tick < tick_period else now + tick_period
        if speed > 0:
            ahead = start + (float(times[k]) - t0) / speed - now
            if ahead > _SLACK:
                sleep(min(ahead, max(next_tick - now, 0.0), _NAP))
                continue
            behind = max(-ahead, 0.0)
            if behind > stats.max_behind:
                stats.max_behind, stats.max_behind_at = behind, k
            stats.final_behind = behind
            if behind > LATE:
                stats.late += 1
        publish(k)
        k += 1
    stats.published = k
    stats.wall = clock() - start
    return stats


def run_replayer(
    plan: ReplayPlan,
    robot: str,
    zenoh_conf: zenoh.Config,
    prefix: str = "mrr",
    speed: float = 1.0,
    stop: threading.Event | None = None,
    linger: float = 0.3,
) -> int:
    """Put ``plan``'s samples on the robot's keys at ``speed`` (0: as fast as possible) until done or ``stop``.

    ``linger`` [s]: how long the session stays open after the last put, for it to leave. Returns 0.
    """
    log = service_logger("replay")
    keys = Keys(robot, prefix)
    stop = stop or stop_on_signals()
    modules = plan.modules
    encoding = msgpack_encoding()
    with open_session(zenoh_conf, what="mrr replay") as session:
        pubs = {
            m: session.declare_publisher(
                keys.sample(m), encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK
            )
            for m in modules
        }
        topology = session.declare_publisher(keys.sim("topology"), encoding=encoding)
        topology_payload = encode(TopologyMsg(modules=modules))
        try:

            def publish(k: int) -> None:
                # stamped as they go out, so an agent can tell how far behind them it runs (its health's lag)
                pubs[int(plan.module[k])].put(encode(plan.message(k)), timestamp=session.new_timestamp())

            last = [0, 0.0]

            def tick(done: int, seconds: float) -> None:
                topology.put(topology_payload)
                rate = (done - last[0]) / max(seconds - last[1], 1e-9)
                at = float(plan.t[done - 1]) if done else float(plan.t[0])
                log.info("t=%.3f s of the log, %d/%d samples, %.0f samples/s", at, done, len(plan), rate)
                last[:] = [done, seconds]

            speed_text = f"speed {speed:g}" if speed > 0 else "as fast as possible"
            log.info(
                "replaying %d samples of module(s) %s from %s (t = %.3f to %.3f s) onto %s/module/<id>/sample, %s",
                len(plan),
                modules,
                plan.source,
                float(plan.t[0]),
                float(plan.t[-1]),
                keys.base,
                speed_text,
            )
            topology.put(topology_payload)
            stats = pace(plan.t, speed, publish, stop, tick)
            if not stop.is_set() and linger > 0:
                stop.wait(linger)
        finally:
            for p in pubs.values():
                p.undeclare()
            topology.undeclare()
    done = stats.published
    reached = float(plan.t[done - 1]) if done else float(plan.t[0])
    rate = done / stats.wall if stats.wall > 0 else float("nan")
    how = f"stopped at t = {reached:.3f} s" if stats.interrupted else f"t = {float(plan.t[0]):.3f} to {reached:.3f} s"
    behind = (
        f"; at most {stats.max_behind * 1e3:.1f} ms behind schedule "
        f"(at t = {float(plan.t[stats.max_behind_at]):.3f} s), "
        f"{stats.final_behind * 1e3:.1f} ms at the end, "
        f"{stats.late} sample(s) more than {LATE * 1e3:g} ms late"
        if speed > 0
        else ""
    )
    print(
        f"mrr replay: {done} samples of module(s) {modules} ({how}) in {stats.wall:.2f} s, {speed_text} "
        f"({rate:,.0f} samples/s){behind}",
        file=sys.stderr,
        flush=True,
    )
    return 0
