"""Recordings as MCAP files: what ``mrr record`` writes, what ``mrr detect`` and ``mrr replay`` read back.

A recording holds one MCAP channel per topic of :mod:`mrr_contract.channels` (``/module/1/sample``,
``/module/1/residual``, ``/supervisor/health``, ...), each with its message's JSON schema (schema
encoding ``jsonschema``, message encoding ``json``: what Foxglove opens), and a metadata record
``mrr`` (robot, key prefix, mrr-fdi version, start time). Log and publish times are the recorder's
wall clock when the message arrived [ns since the epoch].

:func:`read_mcap_samples` turns the ``/module/<id>/sample`` messages into a :class:`~mrr_contract.logs.SampleLog`,
validated as :func:`~mrr_contract.logs.read_sample_log` validates a CSV log; every problem, including a file
that is not MCAP, truncated or corrupt, is a :class:`~mrr_contract.errors.LogFormatError` naming the file.

Pure file I/O: no Zenoh.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.reader import McapReader, make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer
from numpy.typing import NDArray

from .channels import MESSAGE_ENCODING, REJECTED_TOPIC, SCHEMA_ENCODING, schema_of_topic
from .errors import LogFormatError
from .logs import SampleLog
from .sample_rule import SampleRuleError, sample_values

__all__ = [
    "CHUNK_SIZE",
    "Cut",
    "FLUSH_PERIOD",
    "MAGIC",
    "METADATA_NAME",
    "McapMessage",
    "Recording",
    "RecordingWriter",
    "SAMPLE_TOPIC",
    "UNFINISHED",
    "iter_messages",
    "read_mcap_recording",
    "read_mcap_samples",
    "write_recording",
]

# every MCAP file starts and ends with these 8 bytes
MAGIC = b"\x89MCAP0\r\n"
# the metadata record mrr record writes: robot, prefix, version, start time
METADATA_NAME = "mrr"
# [B] of messages per chunk before it is compressed and written: at two modules' 4000 messages a second
# (about 0.6 MB/s of JSON) a chunk every half second, so a recorder killed outright loses about that much
CHUNK_SIZE = 256 * 1024
# [s] between two flushes of what was written to the operating system
FLUSH_PERIOD = 1.0
# a module's samples: /module/<id>/sample
SAMPLE_TOPIC = re.compile(r"^/module/([0-9]+)/sample$")

_MAX_MODULE = 2**31
_U32 = 0xFFFFFFFF


# ---------------------------------------------------------------- writing
class RecordingWriter:
    """An MCAP recording written through ``<path>.part``, renamed to ``path`` by :meth:`close` once complete.

    Each topic gets its channel (and its message's schema, once per schema) when it first comes;
    messages are compact JSON, with a per-channel sequence 1, 2, ... A file that was never closed
    (the process killed) stays ``<path>.part``: ``path`` is a complete MCAP file or absent. Not
    thread-safe: one thread writes.
    """

    def __init__(self, path: str | Path, metadata: Mapping[str, str] | None = None, library: str = "mrr-fdi") -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.counts: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._flush_at = time.monotonic() + FLUSH_PERIOD
        self._file: IO[bytes] | None = open(self.part, "wb")  # noqa: SIM115 - closed by close() or abort()
        try:
            self._writer = Writer(self._file, chunk_size=CHUNK_SIZE)
            self._writer.start(profile="", library=library)
            if metadata:
                self._writer.add_metadata(METADATA_NAME, dict(metadata))
        except BaseException:
            self.abort()
            raise

    @property
    def messages(self) -> int:
        """Messages written so far."""
        return sum(self.counts.values())

    def channel(self, topic: str, key: str | None = None) -> int:
        """The channel id of ``topic``, registered (with its schema) on first use; ``key``: its Zenoh key."""
        cid = self._channels.get(topic)
        if cid is None:
            name, schema = schema_of_topic(topic)
            sid = self._schemas.get(name)
            if sid is None:
                data = json.dumps(schema, separators=(",", ":")).encode()
                sid = self._schemas[name] = self._writer.register_schema(name, SCHEMA_ENCODING, data)
            # the key of a topic's messages; /rejected's carry their own
            metadata = {"zenoh_key": key} if key and topic != REJECTED_TOPIC else {}
            cid = self._channels[topic] = self._writer.register_channel(topic, MESSAGE_ENCODING, sid, metadata)
            self.counts[topic] = 0
        return cid

    def write(self, topic: str, message: Mapping[str, Any], log_time: int, key: str | None = None) -> None:
        """Add ``message`` (a JSON object) on ``topic`` at ``log_time`` [ns]; it is also its publish time.

        Raises:
            ValueError: the message holds a NaN or an infinity (JSON has neither).
            TypeError: it holds something else JSON cannot (bytes, an object).
        """
        data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
        cid = self.channel(topic, key)
        seq = self._sequence.get(cid, 0) + 1
        self._sequence[cid] = seq
        self._writer.add_message(cid, log_time, data, log_time, seq & _U32)
        self.counts[topic] += 1
        now = time.monotonic()
        if now >= self._flush_at and self._file is not None:
            # the chunks written so far reach the file: what a killed recorder leaves is readable up to them
            self._file.flush()
            self._flush_at = now + FLUSH_PERIOD

    def close(self) -> Path:
        """Finish the file (summary, indexes, footer), sync it to disk and rename it into place; returns its path.

        Raises:
            OSError: the file could not be finished; the ``.part`` file is left as it is.
        """
        if self._file is None:
            return self.path
        try:
            self._writer.finish()  # type: ignore[no-untyped-call]
            self._file.flush()
            os.fsync(self._file.fileno())
        except BaseException:
            self.abort(keep=True)  # what was written may still be recovered
            raise
        self._file.close()
        self._file = None
        self.part.replace(self.path)
        return self.path

    def abort(self, keep: bool = False) -> None:
        """Close without finishing; the unfinished ``.part`` file is removed, unless ``keep``."""
        if self._file is not None:
            with contextlib.suppress(OSError):  # the disk that failed a write may fail the flush too
                self._file.close()
            self._file = None
            if not keep:
                self.part.unlink(missing_ok=True)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *_exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_recording(
    path: str | Path, messages: Iterable[tuple[str, Mapping[str, Any], int]], metadata: Mapping[str, str] | None = None
) -> dict[str, int]:
    """Write ``(topic, JSON object, log time [ns])`` messages as a recording; returns the count per topic."""
    with RecordingWriter(path, metadata) as w:
        for topic, message, log_time in messages:
            w.write(topic, message, log_time)
    return dict(w.counts)


# ---------------------------------------------------------------- reading
@dataclass(frozen=True)
class McapMessage:
    """One message of a recording: its topic, times [ns], the channel's sequence and its JSON value."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes
    schema_name: str
    message_encoding: str

    def json(self) -> Any:
        """The message decoded as JSON (raises ``ValueError`` when it is not JSON)."""
        return json.loads(self.data)


@dataclass(frozen=True)
class Recording:
    """A recording's samples (:class:`~mrr_contract.logs.SampleLog`, rows in time order) and what else it holds."""

    samples: SampleLog
    seq: NDArray[np.int64]  # per row of ``samples``: the sample's own ``seq``
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    topics: dict[str, int] = field(default_factory=dict)  # message count per topic, every topic


def _corrupt(path: Path, exc: BaseException) -> LogFormatError:
    return LogFormatError(
        str(path), None, f"not a readable MCAP file: truncated or corrupt ({type(exc).__name__}: {exc})"
    )


def _open(path: Path) -> tuple[IO[bytes], bool]:
    """The file, checked to begin with MCAP's magic, and whether it ends with it (a recording that never
    finished, its writer killed, has no end)."""
    try:
        f = open(path, "rb")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise LogFormatError(str(path), None, f"cannot read: {exc.strerror or exc}") from exc
    try:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            what = "empty" if not head else "not an MCAP file (it does not start with MCAP's magic bytes)"
            raise LogFormatError(str(path), None, what)
        size = f.seek(0, os.SEEK_END)
        if size == len(MAGIC):
            raise LogFormatError(str(path), None, "truncated: the file ends after MCAP's magic bytes")
        finished = size >= 2 * len(MAGIC) and f.seek(size - len(MAGIC)) >= 0 and f.read(len(MAGIC)) == MAGIC
        f.seek(0)
    except BaseException:
        f.close()
        raise
    return f, finished


UNFINISHED = (
    "truncated: the file does not end with MCAP's footer (a recording that did not finish? mrr record leaves an "
    "unfinished one as RUN.mcap.part)"
)


@dataclass
class Cut:
    """Where an unfinished recording's readable part ends: messages read, bytes read of the file's [B]."""

    messages: int = 0
    offset: int = 0
    size: int = 0
    reason: str = ""

    def describe(self) -> str:
        return (
            f"an unfinished recording (no MCAP footer): read {self.messages} message(s) from its first {self.offset} "
            f"of {self.size} bytes, up to the last complete chunk ({self.reason})"
        )


def _stream(path: Path, f: IO[bytes], wanted: list[str] | None, cut: Cut) -> Iterator[McapMessage]:
    """The messages of an unfinished file, record by record, up to where its bytes stop making records."""
    cut.size = f.seek(0, os.SEEK_END)
    f.seek(0)
    schemas: dict[int, Schema] = {}
    chans: dict[int, Channel] = {}
    reader = StreamReader(f, validate_crcs=True)
    try:
        for record in reader.records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                chans[record.id] = record
            elif isinstance(record, Message):
                ch = chans.get(record.channel_id)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                schema = schemas.get(ch.schema_id)
                cut.messages += 1
                yield McapMessage(
                    ch.topic,
                    record.log_time,
                    record.publish_time,
                    record.sequence,
                    record.data,
                    schema.name if schema is not None else "",
                    ch.message_encoding,
                )
            cut.offset = f.tell()
        cut.reason = "the file ends with a complete record"
    except Exception as exc:  # the cut: a record or a chunk whose bytes stop short
        cut.reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _reader(path: Path, f: IO[bytes]) -> McapReader:
    try:
        return make_reader(f, validate_crcs=True)
    except Exception as exc:  # the mcap library raises McapError, ValueError, struct errors... for bad bytes
        raise _corrupt(path, exc) from None


def iter_messages(
    path: str | Path, topics: Iterable[str] | None = None, cut: Cut | None = None
) -> Iterator[McapMessage]:
    """The messages of an MCAP file in the order they were written (every topic, or only ``topics``).

    An unfinished file (no footer: its writer was killed) is refused, unless ``cut`` is given: then its
    messages are read up to its last complete chunk, and ``cut`` says how far that was.

    Raises:
        LogFormatError: the file cannot be read, is not MCAP, is truncated (without ``cut``) or corrupt.
    """
    p = Path(path)
    wanted = None if topics is None else list(topics)
    f, finished = _open(p)
    with f:
        if not finished:
            if cut is None:
                raise LogFormatError(str(p), None, UNFINISHED)
            yield from _stream(p, f, wanted, cut)
            return
        reader = _reader(p, f)
        try:
            for schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
                yield McapMessage(
                    channel.topic,
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                    schema.name if schema is not None else "",
                    channel.message_encoding,
                )
        except LogFormatError:
            raise
        except Exception as exc:
            raise _corrupt(p, exc) from None


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    f, finished = _open(path)
    with f:
        if not finished:  # the records before the cut
            out: dict[str, dict[str, str]] = {}
            with contextlib.suppress(Exception):
                for record in StreamReader(f, validate_crcs=True).records:
                    if isinstance(record, Metadata):
                        out[record.name] = dict(record.metadata)
            return out
        reader = _reader(path, f)
        try:
            return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except Exception as exc:
            raise _corrupt(path, exc) from None


def _sample_topics(path: Path) -> tuple[list[str] | None, dict[str, int]]:
    """The sample topics and the message count per topic, from the summary; ``(None, {})`` without one
    (an unfinished file has none)."""
    f, finished = _open(path)
    if not finished:
        f.close()
        return None, {}
    with f:
        reader = _reader(path, f)
        try:
            summary = reader.get_summary()
        except Exception as exc:
            raise _corrupt(path, exc) from None
    if summary is None:
        return None, {}
    counts: dict[str, int] = {}
    if summary.statistics is not None:
        for cid, n in summary.statistics.channel_message_counts.items():
            ch = summary.channels.get(cid)
            if ch is not None:
                counts[ch.topic] = counts.get(ch.topic, 0) + n
    return sorted({c.topic for c in summary.channels.values() if SAMPLE_TOPIC.match(c.topic)}), counts


def _fields(msg: McapMessage, index: int) -> tuple[float, int, float, float, float, float]:
    """``(t, seq, q, qd, tau_cmd, tau_s)`` of a sample message, or the reason it is not one (``ValueError``)."""
    where = f"message {index} of {msg.topic} (log time {msg.log_time} ns)"
    if msg.message_encoding != MESSAGE_ENCODING:
        raise ValueError(f"{msg.topic}: message encoding {msg.message_encoding!r}, expected {MESSAGE_ENCODING!r}")
    try:
        d = json.loads(msg.data)
    except ValueError as exc:
        raise ValueError(f"{where}: not JSON ({exc})") from None
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(d).__name__}")
    try:
        return sample_values(d)  # the one rule of a sample (mrr_contract.sample_rule), the wire's too
    except SampleRuleError as exc:
        raise ValueError(f"{where}: {exc.detail}") from None


def read_mcap_recording(path: str | Path, recover: bool = True) -> Recording:
    """A recording's samples, each module's ``/module/<id>/sample`` messages, as a validated sample log.

    The rows of every module are interleaved in time order (by ``t``; a tie keeps the order of
    logging), as a CSV log's are; each module's times must strictly increase in the order its
    samples were logged. An unfinished recording (``RUN.mcap.part``: its recorder was killed) is read
    up to its last complete chunk when ``recover``, and the sample log's ``warnings`` say how much that
    was; without ``recover`` it is refused.

    Raises:
        LogFormatError: the file is not a readable MCAP file (missing, not MCAP, truncated, corrupt),
            holds no sample channel or no sample, or a sample message is not a valid sample (not JSON,
            a field missing or extra, not a number, not finite), of a module id out of range, or
            whose time does not increase.
    """
    p = Path(path)
    metadata = _metadata(p)
    topics, counts = _sample_topics(p)
    if topics is not None and not topics:
        found = ", ".join(sorted(counts)) or "none"
        raise LogFormatError(str(p), None, f"no sample channel (/module/<id>/sample) in the recording; topics: {found}")
    cols: list[tuple[float, int, float, float, float, float]] = []
    modules: list[int] = []
    log_times: list[int] = []
    index: dict[str, int] = {}
    seen: dict[str, int] = {}
    cut = Cut() if recover else None
    for msg in iter_messages(p, topics, cut):
        m = SAMPLE_TOPIC.match(msg.topic)
        if m is None:  # a file without a summary: every topic comes
            seen[msg.topic] = seen.get(msg.topic, 0) + 1
            continue
        k = index[msg.topic] = index.get(msg.topic, 0) + 1
        module = int(m.group(1))
        if not 1 <= module <= _MAX_MODULE:
            raise LogFormatError(str(p), None, f"{msg.topic}: module ids are integers from 1 to 2^31")
        try:
            cols.append(_fields(msg, k))
        except ValueError as exc:
            raise LogFormatError(str(p), None, str(exc)) from None
        modules.append(module)
        log_times.append(msg.log_time)
    if topics is None:
        counts = {**seen, **index}
    if not cols:
        if cut is not None and cut.size:
            raise LogFormatError(str(p), None, f"{UNFINISHED}; no sample before its cut: {cut.describe()}")
        if topics is None and not index:
            found = ", ".join(sorted(seen)) or "none"
            raise LogFormatError(
                str(p), None, f"no sample channel (/module/<id>/sample) in the recording; topics: {found}"
            )
        raise LogFormatError(str(p), None, f"no samples: the sample channel(s) {', '.join(topics or index)} are empty")
    data = np.array([c[:1] + c[2:] for c in cols], dtype=np.float64)
    seq = np.array([c[1] for c in cols], dtype=np.int64)
    module_arr = np.array(modules, dtype=np.int64)
    # the order of logging (a writer may put messages in the file out of log-time order), then each module's check
    logged = np.argsort(np.array(log_times, dtype=np.int64), kind="stable")
    data, seq, module_arr = data[logged], seq[logged], module_arr[logged]
    t = data[:, 0]
    for mid in np.unique(module_arr):
        rows = np.flatnonzero(module_arr == mid)
        dt = np.diff(t[rows])
        if (dt <= 0).any():
            k = int(np.flatnonzero(dt <= 0)[0])
            what = "repeats" if dt[k] == 0 else "goes back from"
            raise LogFormatError(
                str(p),
                None,
                f"module {int(mid)}: t={float(t[rows[k + 1]])!r} (its sample {k + 2}) {what} "
                f"t={float(t[rows[k]])!r} of its previous sample",
            )
    order = np.argsort(t, kind="stable")
    data, seq, module_arr = data[order], seq[order], module_arr[order]
    comments = tuple(
        f"{name}: " + ", ".join(f"{k}={v}" for k, v in sorted(values.items())) for name, values in metadata.items()
    )
    t, q, qd, tau_cmd, tau_s = (np.ascontiguousarray(data[:, j]) for j in range(5))
    warnings = (cut.describe(),) if cut is not None and cut.size else ()
    samples = SampleLog(str(p), t, module_arr, q, qd, tau_cmd, tau_s, comments, warnings)
    return Recording(samples, seq, metadata, dict(sorted(counts.items())))


def read_mcap_samples(path: str | Path) -> SampleLog:
    """The samples of an MCAP recording as a sample log (:func:`read_mcap_recording`'s rules and errors)."""
    return read_mcap_recording(path).samples
