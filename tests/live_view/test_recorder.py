"""The recorder's queue and writer thread, without Zenoh: puts in, a finished MCAP file out."""

from __future__ import annotations

import base64
import json
import threading
from pathlib import Path
from typing import Any

import msgpack
import pytest

from live_view.recorder import Recorder, recording_metadata
from mrr_contract.channels import REJECTED_TOPIC, SUPERVISOR_HEALTH_TOPIC, message_class
from mrr_contract.recording import RecordingWriter, iter_messages, read_mcap_recording
from mrr_contract.wire import Keys, ResidualMsg, SampleMsg, TopologyMsg, encode, encode_residual_batch

KEYS = Keys("paper_two_link")
S = 1_000_000_000


def sample_payload(k: int) -> bytes:
    return encode(SampleMsg(t=0.001 * k, seq=k, q=0.1, qd=0.2 * k, tau_cmd=0.03, tau_s=-0.4))


def residual_payload(k: int) -> bytes:
    msg = ResidualMsg(
        module=1, t=0.001 * k, seq=k, e=1e-4, threshold=1e-3, fault=False, tau_f=0.1, tau_f_hat=0.1,
        theta_hat=[0.1, 0.01, 0.01, 100.0],
    )  # fmt: skip
    return encode(msg)


def test_puts_are_translated_and_written_bad_ones_kept_on_rejected(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    writer = RecordingWriter(out, recording_metadata(KEYS, "mrr", 1_765_000_000 * S))
    rec = Recorder(writer, KEYS)
    rec.start()
    for k in range(1, 6):
        rec.put(KEYS.sample(1), sample_payload(k), S + 10 * k)
        rec.put(KEYS.residual(1), residual_payload(k), S + 10 * k + 1)
    rec.put(KEYS.sample(2), b"\xc1 not msgpack", S + 100)
    nan = msgpack.packb({"t": 0.1, "seq": 1, "q": float("nan"), "qd": 0.0, "tau_cmd": 0.0, "tau_s": 0.0})
    rec.put(KEYS.sample(2), nan, S + 101)
    rec.put("mrr/another_robot/module/1/sample", sample_payload(1), S + 102)  # not this robot's: left out
    rec.put(KEYS.sim("topology"), encode(TopologyMsg(modules=[1, 2])), S + 50)  # the clock went back
    rec.log(SUPERVISOR_HEALTH_TOPIC, {"robot": "paper_two_link", "level": 0, "message": "all OK", "stamp": 1.0,
                                      "modules": [], "rejected": {}}, S + 200)  # fmt: skip
    path = rec.close()
    assert path == out and out.exists() and not writer.part.exists()
    assert rec.ignored == 1
    counts = rec.counts
    assert counts == {
        "/module/1/sample": 5,
        "/module/1/residual": 5,
        REJECTED_TOPIC: 2,
        "/sim/topology": 1,
        SUPERVISOR_HEALTH_TOPIC: 1,
    }
    assert rec.summary(2.0).startswith(f"14 messages in 2.0 s to {out}: /module/1/residual 5, /module/1/sample 5")
    messages = list(iter_messages(out))
    log_times = [m.log_time for m in messages]
    assert log_times == sorted(log_times)  # held non-decreasing in the order received
    rejected = [m.json() for m in messages if m.topic == REJECTED_TOPIC]
    assert [r["key"] for r in rejected] == [KEYS.sample(2)] * 2
    assert rejected[0]["reason"].startswith("not_msgpack") and base64.b64decode(rejected[0]["payload_base64"]) == (
        b"\xc1 not msgpack"
    )
    assert rejected[1]["reason"].startswith("non_finite") and base64.b64decode(rejected[1]["payload_base64"]) == nan
    for m in messages:  # each valid message is its topic's
        cls = message_class(m.topic)
        if cls is not None:
            cls.model_validate_json(m.data)
    recording = read_mcap_recording(out)
    assert recording.samples.t.tolist() == [0.001 * k for k in range(1, 6)]
    assert recording.seq.tolist() == [1, 2, 3, 4, 5]
    meta = recording.metadata["mrr"]
    assert meta["robot"] == "paper_two_link" and meta["prefix"] == "mrr" and meta["key_expr"] == "mrr/paper_two_link/**"
    assert meta["start_time"] == "2025-12-06T05:46:40.000+00:00" and meta["mrr_fdi_version"]


def test_the_channel_knows_its_zenoh_key(tmp_path: Path) -> None:
    rec = Recorder(RecordingWriter(tmp_path / "run.mcap"), KEYS)
    rec.start()
    rec.put(KEYS.sample(3), sample_payload(1), S)
    rec.close()
    from mcap.reader import make_reader

    with open(tmp_path / "run.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert [(c.topic, c.metadata) for c in summary.channels.values()] == [
        ("/module/3/sample", {"zenoh_key": "mrr/paper_two_link/module/3/sample"})
    ]


def test_a_file_that_cannot_be_written_stops_the_recording_and_keeps_what_came_before(tmp_path: Path) -> None:
    writer = RecordingWriter(tmp_path / "run.mcap")
    failed = threading.Event()
    rec = Recorder(writer, KEYS, on_error=failed.set)
    rec.start()
    rec.put(KEYS.sample(1), sample_payload(1), S)
    write = writer.write

    def full(*args: Any, **kw: Any) -> None:
        if args[0] == "/module/1/sample" and args[1]["seq"] == 2:
            raise OSError(28, "No space left on device")
        write(*args, **kw)

    writer.write = full  # type: ignore[method-assign]
    rec.put(KEYS.sample(1), sample_payload(2), S + 1)
    assert failed.wait(5)
    rec.put(KEYS.sample(1), sample_payload(3), S + 2)  # drained, not written
    assert rec.close() == tmp_path / "run.mcap"
    assert isinstance(rec.error, OSError) and not writer.part.exists()
    assert read_mcap_recording(tmp_path / "run.mcap").seq.tolist() == [1]


def test_a_file_that_cannot_be_finished_is_left_unfinished(tmp_path: Path) -> None:
    writer = RecordingWriter(tmp_path / "run.mcap")
    rec = Recorder(writer, KEYS)
    rec.put(KEYS.sample(1), sample_payload(1), S)

    def broken() -> None:
        raise OSError(5, "Input/output error")

    writer._writer.finish = broken  # type: ignore[method-assign]
    assert rec.close() is None and isinstance(rec.error, OSError)
    assert writer.part.exists() and not (tmp_path / "run.mcap").exists()


def test_an_unfinished_file_is_only_the_part_and_an_exception_removes_it(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    w = RecordingWriter(out)
    w.write(
        "/module/1/sample", json.loads(json.dumps({"t": 0.0, "seq": 1, "q": 0, "qd": 0, "tau_cmd": 0, "tau_s": 0})), S
    )
    assert w.part.exists() and not out.exists()  # a killed recorder leaves RUN.mcap.part, never a broken RUN.mcap
    with pytest.raises(RuntimeError), RecordingWriter(out) as w2:
        w2.write("/module/1/sample", {"t": 0.0, "seq": 1, "q": 0, "qd": 0, "tau_cmd": 0, "tau_s": 0}, S)
        raise RuntimeError("boom")
    assert not out.exists() and not w2.part.exists()
    w.abort()


def test_a_message_json_cannot_hold_goes_to_rejected(tmp_path: Path) -> None:
    rec = Recorder(RecordingWriter(tmp_path / "run.mcap"), KEYS)
    rec.log(
        SUPERVISOR_HEALTH_TOPIC, {"robot": "x", "level": 0, "stamp": float("inf")}, S
    )  # never started: close writes
    rec.close()
    [m] = list(iter_messages(tmp_path / "run.mcap"))
    assert m.topic == REJECTED_TOPIC and m.json()["reason"].startswith("not JSON")


def test_messages_missing_by_seq_are_counted_per_topic_and_said(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    rec = Recorder(RecordingWriter(out, recording_metadata(KEYS, "mrr", 1_765_000_000 * S)), KEYS)
    rec.start()
    for i, k in enumerate([1, 2, 5, 6, 6, 10, 3]):  # 3-4 and 7-9 never came; a duplicate and a late one
        rec.put(KEYS.residual(1), residual_payload(k), S + i)
    for i, k in enumerate(range(1, 4)):
        rec.put(KEYS.sample(1), sample_payload(k), S + 100 + i)
    rec.close()
    assert rec.missing == {"/module/1/residual": 5, "/module/1/sample": 0}
    assert rec.summary(1.0).endswith("missing by seq (never received): /module/1/residual 5, /module/1/sample 0")


def test_a_batch_of_residuals_is_recorded_as_its_residuals_one_message_each(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    rec = Recorder(RecordingWriter(out, recording_metadata(KEYS, "mrr", 1_765_000_000 * S)), KEYS)
    rec.start()
    rows = [(0.001 * k, k, 1e-4, 1e-3, k == 6, 0.1, 0.1, (0.1, 0.01, 0.01, 100.0)) for k in (1, 2, 5, 6)]
    rec.put(KEYS.residuals(1), encode_residual_batch(1, rows[:2]), S)
    rec.put(KEYS.residuals(1), encode_residual_batch(1, rows[2:]), S + 1)  # 3-4 never came
    rec.put(KEYS.residual(1), residual_payload(7), S + 2)  # and one alone, on the same topic
    rec.put(KEYS.residuals(1), msgpack.packb([1, 2]), S + 3)  # not a batch: kept on /rejected
    rec.close()
    got = [(m.topic, m.log_time, m.json()) for m in iter_messages(out)]
    residuals = [(t, msg) for topic, t, msg in got if topic == "/module/1/residual"]
    assert [msg["seq"] for _t, msg in residuals] == [1, 2, 5, 6, 7]
    assert [t for t, _msg in residuals] == [S, S, S + 1, S + 1, S + 2]  # each at its batch's receive time
    assert ResidualMsg.model_validate(residuals[3][1]).fault and not residuals[2][1]["fault"]
    assert rec.missing["/module/1/residual"] == 2
    [bad] = [msg for topic, _t, msg in got if topic == REJECTED_TOPIC]
    assert bad["key"] == KEYS.residuals(1) and bad["reason"].startswith("malformed")
    # the topic's channel names the key of one residual, whichever way they came
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channel_keys = {c.topic: c.metadata.get("zenoh_key") for c in summary.channels.values()}
    assert channel_keys["/module/1/residual"] == KEYS.residual(1)
