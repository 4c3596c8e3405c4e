"""``mrr record --out RUN.mcap``: everything put under the robot's keys, into an MCAP file Foxglove opens.

One Zenoh session subscribes to ``<prefix>/<robot>/**``; each put becomes a message on its topic
(:func:`mrr_contract.channels.translate`: ``/module/1/sample``, ``/module/1/residual``, ...; a
payload that is no valid message goes to ``/rejected`` with its key, bytes and reason). The
supervisor's aggregated health, a query, is asked on the same session (2 Hz by default) and
logged on ``/supervisor/health``. The Zenoh callback only timestamps the payload and queues it;
one writer thread translates and writes (:class:`Recorder`), so the bus is never held by the
disk. SIGINT, SIGTERM or ``duration`` end it: the queue is drained, the file finished and renamed
from ``RUN.mcap.part`` to ``RUN.mcap``, and the session closed.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import queue
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import zenoh

from mrr_contract.channels import (
    REJECTED_TOPIC,
    SUPERVISOR_HEALTH_TOPIC,
    key_of_topic,
    rejected_payload,
    to_json,
    translate_all,
)
from mrr_contract.client import SupervisorClient
from mrr_contract.recording import RecordingWriter
from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.wire import Keys
from mrr_contract.zenoh_session import open_session

from .polling import poll_supervisor_health

__all__ = ["Recorder", "recording_metadata", "run_recorder"]

_STOP = None
# (Zenoh key, payload) of a put, or (topic, JSON object) of a message made here; with the receive time [ns]
_Item = tuple[bool, str, Any, int]


def _version() -> str:
    try:
        return importlib.metadata.version("mrr-fdi")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def recording_metadata(keys: Keys, prefix: str, start_ns: int) -> dict[str, str]:
    """The ``mrr`` metadata record: robot, key prefix, the keys recorded, mrr-fdi version, start time."""
    start = datetime.datetime.fromtimestamp(start_ns / 1e9, tz=datetime.UTC)
    return {
        "robot": keys.robot,
        "prefix": prefix,
        "key_expr": f"{keys.base}/**",
        "mrr_fdi_version": _version(),
        "start_time": start.isoformat(timespec="milliseconds"),
        "start_time_ns": str(start_ns),
    }


class Recorder:
    """A queue and the thread that empties it into a :class:`~mrr_contract.recording.RecordingWriter`.

    :meth:`put` (a Zenoh callback's) and :meth:`log` only queue; the writer thread translates each
    put (:func:`~mrr_contract.channels.translate`) and writes it. Log times are the receive times
    [ns], held non-decreasing in the order received. A message that cannot be written goes to
    ``/rejected``, never stops the recording; a file that cannot be written stops it
    (:attr:`error`, and ``on_error``), and what was written before is kept.
    """

    def __init__(self, writer: RecordingWriter, keys: Keys, on_error: Any = None, log: Any = None) -> None:
        self.writer = writer
        self.keys = keys
        self.error: BaseException | None = None
        self.ignored = 0  # puts on keys that carry no message (none are expected)
        self._on_error = on_error
        self._log = log
        self._queue: queue.SimpleQueue[_Item | None] = queue.SimpleQueue()
        self._last = 0
        # per topic of numbered messages (samples, residuals): the last seq seen, and how many never came
        self._last_seq: dict[str, int] = {}
        self.missing: dict[str, int] = {}
        self._thread = threading.Thread(target=self._run, name="mrr-record-writer", daemon=True)
        self._closed = False

    def start(self) -> None:
        self._thread.start()

    def put(self, key: str, payload: bytes, receive_ns: int) -> None:
        """Queue a put on ``key`` received at ``receive_ns`` [ns since the epoch]."""
        self._queue.put((True, key, payload, receive_ns))

    def log(self, topic: str, message: Mapping[str, Any], receive_ns: int) -> None:
        """Queue a message made here (the supervisor's health) for ``topic``."""
        self._queue.put((False, topic, message, receive_ns))

    @property
    def pending(self) -> int:
        """Messages queued, not yet written."""
        return self._queue.qsize()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic so far."""
        return dict(self.writer.counts)

    def _write(self, item: _Item) -> None:
        is_put, name, body, receive_ns = item
        log_time = self._last = max(receive_ns, self._last)
        if is_put:
            key, payload = name, bytes(body)
            try:
                # a batch of residuals: its residuals, each on /module/<id>/residual as if it had come alone
                out = translate_all(self.keys, key, payload)
            except Exception as exc:  # translate refuses bad payloads itself: this is a bug, still not fatal
                out = [(REJECTED_TOPIC, rejected_payload(key, payload, f"{type(exc).__name__}: {exc}"))]
            if not out:
                self.ignored += 1
                return
            # the key of the topic's messages, once a put (a batch's residuals are all /module/<id>/residual's)
            first = out[0][0]
            own = key if first == REJECTED_TOPIC else key_of_topic(self.keys, first)
        else:
            key = own = key_of_topic(self.keys, name)
            payload = b""
            out = [(name, body)]
        for topic, message in out:
            seq = message.get("seq") if isinstance(message, Mapping) else None
            if type(seq) is int:
                self._count_gap(topic, seq)
            try:
                self.writer.write(topic, message, log_time, own)
            except (ValueError, TypeError) as exc:  # not JSON-serializable (a NaN...): kept as it came
                self.writer.write(REJECTED_TOPIC, rejected_payload(key, payload, f"not JSON: {exc}"), log_time, key)

    def _count_gap(self, topic: str, seq: int) -> None:
        """Count the seqs skipped on ``topic`` (lost on the way, or never sent); one that goes back (a restarted
        publisher) starts the count afresh."""
        last = self._last_seq.get(topic)
        if last is not None and seq > last + 1:
            self.missing[topic] = self.missing.get(topic, 0) + seq - last - 1
        elif topic not in self.missing:
            self.missing[topic] = 0
        if last is None or seq > last or seq < last - 1000:
            self._last_seq[topic] = seq

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self.error is not None:
                continue  # the file failed: drain, write nothing
            try:
                self._write(item)
            except Exception as exc:  # the disk: full, gone, read-only
                self.error = exc
                if self._log is not None:
                    self._log.error("cannot write %s: %s: %s", self.writer.part, type(exc).__name__, exc)
                if self._on_error is not None:
                    self._on_error()

    def close(self) -> Path | None:
        """Write what is queued, finish the file and rename it into place; returns its path.

        After a write error (:attr:`error`) the file is still finished, with what came before the
        error, when it can be; ``None`` when it cannot (its ``.part`` is then left as it is).
        """
        if not self._closed:
            self._closed = True
            self._queue.put(_STOP)
            if self._thread.is_alive():
                self._thread.join()
            else:  # never started: write here
                while (item := self._queue.get()) is not _STOP:
                    self._write(item)
        try:
            return self.writer.close()
        except OSError as exc:
            if self.error is None:
                self.error = exc
            if self._log is not None:
                self._log.error("cannot finish %s: %s", self.writer.part, exc)
            self.writer.abort(keep=True)
            return None

    def summary(self, seconds: float) -> str:
        """One line: messages, duration, file, count per topic."""
        counts = self.counts
        total = sum(counts.values())
        per_topic = ", ".join(f"{t} {n}" for t, n in sorted(counts.items())) or "nothing"
        line = f"{total} messages in {seconds:.1f} s to {self.writer.path}: {per_topic}"
        if self.missing:
            gaps = ", ".join(f"{t} {n}" for t, n in sorted(self.missing.items()))
            line += f"; missing by seq (never received): {gaps}"
        return line


def run_recorder(
    robot: str,
    zenoh_conf: zenoh.Config,
    out: str | Path,
    prefix: str = "mrr",
    duration: float | None = None,
    health_period: float = 0.5,
    progress_period: float = 5.0,
    stop: threading.Event | None = None,
) -> int:
    """Record the robot's keys into ``out`` until ``stop`` (default: SIGINT/SIGTERM) or ``duration`` [s].

    ``health_period`` [s]: how often the supervisor's health is asked (0: never). Returns 0, or 1
    when the file could not be written (its error logged; what came before it is kept when it can be).
    """
    log = service_logger("record")
    keys = Keys(robot, prefix)
    stop = stop or stop_on_signals()
    with open_session(zenoh_conf, what="mrr record") as session:
        start_ns = time.time_ns()
        writer = RecordingWriter(out, recording_metadata(keys, prefix, start_ns))
        recorder = Recorder(writer, keys, on_error=stop.set, log=log)
        recorder.start()
        done = threading.Event()
        t0 = time.monotonic()
        poller: threading.Thread | None = None
        subscriber: zenoh.Subscriber[None] | None = None
        try:

            @guarded(log, "a put")
            def on_put(sample: zenoh.Sample) -> None:
                if sample.kind == zenoh.SampleKind.PUT:
                    recorder.put(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())

            subscriber = session.declare_subscriber(f"{keys.base}/**", on_put)
            if health_period > 0:
                poller = threading.Thread(
                    target=poll_supervisor_health,
                    args=(
                        SupervisorClient(session, robot=robot, prefix=prefix, timeout=min(1.0, health_period)),
                        health_period,
                        done,
                        # each answer onto /supervisor/health; a silence is not recorded
                        lambda health: recorder.log(SUPERVISOR_HEALTH_TOPIC, to_json(health), time.time_ns()),
                        lambda _reason: None,
                        log,
                    ),
                    name="mrr-record-health",
                    daemon=True,
                )
                poller.start()
            log.info("recording %s/** to %s (written as %s until it is finished)", keys.base, writer.path, writer.part)
            deadline = None if duration is None else t0 + duration
            last = (t0, 0)
            while not stop.is_set():
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    break
                wait = progress_period if deadline is None else min(progress_period, deadline - now)
                if stop.wait(max(wait, 0.0)):
                    break
                now, total = time.monotonic(), writer.messages
                if now - last[0] >= progress_period * 0.99:
                    rate = (total - last[1]) / max(now - last[0], 1e-9)
                    log.info("%d messages in %.0f s (%.0f/s), %d queued", total, now - t0, rate, recorder.pending)
                    last = (now, total)
        finally:
            done.set()
            if subscriber is not None:
                subscriber.undeclare()
            if poller is not None:
                poller.join(timeout=5.0)
            path = recorder.close()
        seconds = time.monotonic() - t0
    if recorder.ignored:
        log.info("%d puts on keys of no message were left out", recorder.ignored)
    if path is None:
        print(f"mrr record: the recording failed, {writer.part} is unfinished: {recorder.error}", file=sys.stderr)
        return 1
    print(f"mrr record: {recorder.summary(seconds)}", file=sys.stderr, flush=True)
    if recorder.error is not None:
        print(f"mrr record: stopped by an error writing the file: {recorder.error}", file=sys.stderr)
        return 1
    return 0
