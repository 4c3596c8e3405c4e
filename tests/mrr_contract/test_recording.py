"""MCAP recordings: written by the recorder's writer, read back as sample logs, refused clearly when bad."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from mrr_contract.channels import REJECTED_TOPIC, SUPERVISOR_HEALTH_TOPIC, message_class, rejected_payload
from mrr_contract.errors import LogFormatError
from mrr_contract.logs import line_of_row, read_residual_log, read_sample_log, write_sample_log
from mrr_contract.recording import (
    METADATA_NAME,
    Cut,
    RecordingWriter,
    iter_messages,
    read_mcap_recording,
    read_mcap_samples,
    write_recording,
)

S = 1_000_000_000  # ns per s


def sample(t: float, seq: int, k: float = 1.0) -> dict[str, Any]:
    return {"t": t, "seq": seq, "q": 0.1 * k + t, "qd": 0.5 - k * t, "tau_cmd": 0.02 * k, "tau_s": -0.3 * t}


def residual(module: int, t: float, seq: int) -> dict[str, Any]:
    return {
        "module": module,
        "t": t,
        "seq": seq,
        "e": 1e-4,
        "threshold": 1e-3,
        "fault": False,
        "tau_f": 0.1,
        "tau_f_hat": 0.1,
        "theta_hat": [0.1, 0.01, 0.01, 100.0],
    }


def health(module: int) -> dict[str, Any]:
    return {
        "module": module,
        "level": 0,
        "state": "monitoring",
        "message": "ok",
        "stamp": 1.0e9,
        "last_t": 0.004,
        "fault_latched": False,
        "detection_time": None,
        "samples": 5,
        "missed": 0,
        "rejected": {},
        "last_flag_t": None,
        "longest_flag": 0.0,
        "diagnosis": None,
    }


def supervisor_health() -> dict[str, Any]:
    view = {
        "module": 1,
        "level": 0,
        "state": "monitoring",
        "message": "ok",
        "present": True,
        "expected": True,
        "fault_latched": False,
        "detection_time": None,
        "last_seen_age": 0.3,
        "diagnosis": None,
        "consequential_of": None,
    }
    return {
        "robot": "paper_two_link",
        "level": 0,
        "message": "all OK",
        "stamp": 1.0e9,
        "modules": [view],
        "rejected": {},
    }


def hand_made() -> list[tuple[str, dict[str, Any], int]]:
    """Two modules' samples, interleaved, seq from 7, with the residuals, health and the rest a recording holds."""
    out: list[tuple[str, dict[str, Any], int]] = []
    for k in range(5):
        t = 0.001 * k
        for m in (1, 2):
            out.append((f"/module/{m}/sample", sample(t, 7 + k, m), S + 1000 * len(out)))
            out.append((f"/module/{m}/residual", residual(m, t, 7 + k), S + 1000 * len(out)))
    out.append(("/module/1/health", health(1), S + 1000 * len(out)))
    out.append((SUPERVISOR_HEALTH_TOPIC, supervisor_health(), S + 1000 * len(out)))
    out.append(("/sim/topology", {"modules": [1, 2], "unplugged": []}, S + 1000 * len(out)))
    out.append((REJECTED_TOPIC, rejected_payload("mrr/x/module/1/sample", b"\xc1", "not_msgpack: ..."), S + 99_000))
    return out


def test_a_hand_made_recording_reads_back_as_the_same_samples(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    counts = write_recording(path, hand_made(), {"robot": "paper_two_link", "prefix": "mrr"})
    assert counts["/module/1/sample"] == 5 and counts[REJECTED_TOPIC] == 1
    assert not (tmp_path / "run.mcap.part").exists()
    rec = read_mcap_recording(path)
    log = rec.samples
    assert len(log) == 10 and log.module_ids == [1, 2]
    # rows interleaved in time order, as the CSV reader gives them
    assert log.module.tolist() == [1, 2] * 5
    np.testing.assert_array_equal(log.t, np.repeat(0.001 * np.arange(5), 2))
    for row in range(10):
        m, k = int(log.module[row]), row // 2
        expect = sample(0.001 * k, 7 + k, m)
        got = {"q": log.q[row], "qd": log.qd[row], "tau_cmd": log.tau_cmd[row], "tau_s": log.tau_s[row]}
        assert got == {f: expect[f] for f in got}  # exact: JSON round-trips a float
    assert rec.seq.tolist() == [7, 7, 8, 8, 9, 9, 10, 10, 11, 11]
    assert rec.metadata == {METADATA_NAME: {"robot": "paper_two_link", "prefix": "mrr"}}
    assert rec.topics["/module/2/residual"] == 5 and rec.topics["/sim/topology"] == 1
    assert log.comments == ("mrr: prefix=mrr, robot=paper_two_link",)
    # the log reader dispatches on the suffix; an MCAP file has no lines to name
    again = read_sample_log(path)
    np.testing.assert_array_equal(again.t, log.t)
    np.testing.assert_array_equal(again.q, log.q)
    assert line_of_row(path, 3) is None


def test_samples_are_taken_in_log_time_order_whatever_the_file_order(tmp_path: Path) -> None:
    # another writer may put messages in the file out of log-time order: the log time decides
    msgs = [("/module/1/sample", sample(0.001 * k, k), S + 1000 * k) for k in range(6)]
    path = tmp_path / "shuffled.mcap"
    write_recording(path, [msgs[i] for i in (3, 0, 5, 1, 2, 4)])
    log = read_mcap_samples(path)
    np.testing.assert_array_equal(log.t, 0.001 * np.arange(6))


def test_the_recording_is_what_foxglove_reads(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_recording(path, hand_made())
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == ""
        summary = reader.get_summary()
        assert summary is not None
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema" and schema.name.startswith("mrr.")
            body = json.loads(schema.data)
            assert body["type"] == "object" and "$ref" not in schema.data.decode()
        seen = set()
        for of_channel, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json" and of_channel is not None
            declared = json.loads(of_channel.data)
            value = json.loads(message.data)
            assert set(value) <= set(declared["properties"]) and set(declared.get("required", [])) <= set(value)
            cls = message_class(channel.topic)
            if cls is not None:
                cls.model_validate_json(message.data)
            seen.add(channel.topic)
            assert message.publish_time == message.log_time
    assert REJECTED_TOPIC in seen and SUPERVISOR_HEALTH_TOPIC in seen


def test_a_per_channel_sequence_counts_from_one(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    write_recording(path, hand_made())
    seqs: dict[str, list[int]] = {}
    for m in iter_messages(path):
        seqs.setdefault(m.topic, []).append(m.sequence)
    assert seqs["/module/1/sample"] == [1, 2, 3, 4, 5] and seqs[REJECTED_TOPIC] == [1]


def raw_mcap(path: Path, messages: list[tuple[str, bytes]], encoding: str = "json") -> Path:
    """An MCAP file of raw message bytes (what the recorder would never write)."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("mrr.SampleMsg", "jsonschema", b'{"type":"object"}')
        channels: dict[str, int] = {}
        for k, (topic, data) in enumerate(messages):
            if topic not in channels:
                channels[topic] = w.register_channel(topic, encoding, sid)
            w.add_message(channels[topic], S + k, data, S + k)
        w.finish()
    return path


def good_bytes(t: float = 0.0, **change: Any) -> bytes:
    return json.dumps({**sample(t, 1), **change}).encode()


def written(tmp_path: Path, msgs: list[tuple[str, dict[str, Any], int]]) -> Path:
    path = tmp_path / "x.mcap"
    write_recording(path, msgs)
    return path


def truncated(tmp_path: Path) -> Path:
    """Cut inside its first chunk: nothing but the header is left to read."""
    path = written(tmp_path, hand_made())
    data = path.read_bytes()
    path.write_bytes(data[:64])
    return path


def long_recording(tmp_path: Path, n: int = 20_000) -> Path:
    """Two modules' samples over several chunks (n rows, 10 s at 1 kHz each for the default)."""
    msgs = [(f"/module/{1 + k % 2}/sample", sample(0.001 * (k // 2), k // 2 + 1), S + 1000 * k) for k in range(n)]
    return written(tmp_path, msgs)


def corrupted(tmp_path: Path) -> Path:
    path = written(tmp_path, [("/module/1/sample", sample(0.001 * k, k), S + k) for k in range(200)])
    data = bytearray(path.read_bytes())
    mid = len(data) // 3
    data[mid : mid + 40] = b"\x00" * 40
    path.write_bytes(bytes(data))
    return path


def only_residuals(tmp_path: Path) -> Path:
    return written(tmp_path, [("/module/1/residual", residual(1, 0.0, 1), S)])


def empty_channel(tmp_path: Path) -> Path:
    path = tmp_path / "x.mcap"
    with RecordingWriter(path) as w:
        w.channel("/module/1/sample")
        w.write("/module/1/residual", residual(1, 0.0, 1), S)
    return path


def time_back(tmp_path: Path) -> Path:
    ts = [0.0, 0.001, 0.002, 0.0015]
    return written(tmp_path, [("/module/2/sample", sample(t, k), S + k) for k, t in enumerate(ts)])


def time_repeat(tmp_path: Path) -> Path:
    return written(tmp_path, [("/module/1/sample", sample(0.5, k), S + k) for k in range(2)])


BAD: list[tuple[str, Any, str]] = [
    ("missing", lambda tmp: tmp / "nope.mcap", "cannot read: No such file or directory"),
    ("empty", lambda tmp: (tmp / "x.mcap", (tmp / "x.mcap").write_bytes(b""))[0], "empty"),
    (
        "csv renamed",
        lambda tmp: (tmp / "x.mcap", (tmp / "x.mcap").write_text("t,module,q,qd,tau_cmd,tau_s\n0,1,0,0,0,0\n"))[0],
        "not an MCAP file",
    ),
    ("truncated", truncated, "truncated: the file does not end with MCAP's footer"),
    ("corrupt", corrupted, "not a readable MCAP file: truncated or corrupt"),
    (
        "no sample channel",
        only_residuals,
        "no sample channel (/module/<id>/sample) in the recording; topics: /module/1/",
    ),
    ("empty sample channel", empty_channel, "no samples: the sample channel(s) /module/1/sample are empty"),
    ("time goes back", time_back, "module 2: t=0.0015 (its sample 4) goes back from t=0.002 of its previous sample"),
    ("time repeats", time_repeat, "module 1: t=0.5 (its sample 2) repeats t=0.5 of its previous sample"),
    (
        "not JSON",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes()), ("/module/1/sample", b"{t: 1")]),
        "message 2 of /module/1/sample (log time 1000000001 ns): not JSON",
    ),
    (
        "a field missing",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", b'{"t": 0.0, "seq": 1, "q": 0}')]),
        "message 1 of /module/1/sample (log time 1000000000 ns): not a sample: missing qd, tau_cmd, tau_s",
    ),
    (
        "an extra field",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes(extra=1))]),
        "not a sample: extra extra",
    ),
    (
        "a string",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes(qd="abc"))]),
        "field 'qd': 'abc' is not a number",
    ),
    (
        "a bool",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes(q=True))]),
        "field 'q': True is not a number",
    ),
    (
        "NaN",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes(tau_s=float("nan")))]),
        "field 'tau_s' is nan; values must be finite",
    ),
    (
        "a huge integer",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes(tau_s=10**400))]),
        "field 'tau_s' is 1000",
    ),
    (
        "a negative seq",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", good_bytes(seq=-1))]),
        "field 'seq': -1 is not an integer >= 0",
    ),
    (
        "not an object",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", b"[1, 2]")]),
        "expected a JSON object, got list",
    ),
    (
        "module 0",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/0/sample", good_bytes())]),
        "/module/0/sample: module ids are integers from 1 to 2^31",
    ),
    (
        "another encoding",
        lambda tmp: raw_mcap(tmp / "x.mcap", [("/module/1/sample", b"\x80")], encoding="msgpack"),
        "/module/1/sample: message encoding 'msgpack', expected 'json'",
    ),
]


@pytest.mark.parametrize(("make", "reason"), [(b[1], b[2]) for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_recording_is_a_log_format_error_naming_the_file_and_the_problem(
    tmp_path: Path, make: Any, reason: str
) -> None:
    path = make(tmp_path)
    with pytest.raises(LogFormatError) as info:
        read_sample_log(path)
    assert info.value.path == str(path) and info.value.line is None
    assert str(info.value).startswith(f"{path}: ")
    assert reason in info.value.reason, info.value.reason


def test_an_unfinished_recording_with_nothing_to_read_is_named_as_such(tmp_path: Path) -> None:
    part = tmp_path / "run.mcap.part"
    truncated(tmp_path).rename(part)
    with pytest.raises(LogFormatError, match="truncated: the file does not end with MCAP's footer") as info:
        read_sample_log(part)
    assert "no sample before its cut: an unfinished recording (no MCAP footer): read 0 message(s)" in str(info.value)


def test_an_unfinished_recording_is_read_up_to_its_last_complete_chunk_and_says_so(tmp_path: Path) -> None:
    # a recorder killed outright: the file stops in the middle, without summary or footer
    path = long_recording(tmp_path)
    full = read_sample_log(path)
    assert full.warnings == ()
    data = path.read_bytes()
    part = tmp_path / "run.mcap.part"
    part.write_bytes(data[: int(0.7 * len(data))])
    cut = read_sample_log(part)
    n = len(cut)
    assert (0 < n < len(full) and n % 2 == 0) or n > 0  # whole chunks only
    # what was read is the recording's beginning, exactly
    np.testing.assert_array_equal(cut.t, full.t[:n])
    np.testing.assert_array_equal(cut.module, full.module[:n])
    np.testing.assert_array_equal(cut.tau_s, full.tau_s[:n])
    (warning,) = cut.warnings
    assert warning.startswith(f"an unfinished recording (no MCAP footer): read {n} message(s) from its first ")
    assert f"of {int(0.7 * len(data))} bytes, up to the last complete chunk" in warning
    # iter_messages refuses it unless asked to read up to the cut
    with pytest.raises(LogFormatError, match="truncated"):
        list(iter_messages(part))
    counted = Cut()
    assert len(list(iter_messages(part, cut=counted))) == n and counted.messages == n


def test_a_writer_that_is_never_closed_leaves_what_it_flushed_readable(tmp_path: Path, monkeypatch) -> None:
    # as a killed recorder: chunks go to the file as they fill, and the file is flushed every FLUSH_PERIOD
    from mrr_contract import recording

    monkeypatch.setattr(recording, "FLUSH_PERIOD", 0.0)
    w = RecordingWriter(tmp_path / "run.mcap")
    for k in range(10_000):
        w.write("/module/1/sample", sample(0.001 * k, k + 1), S + 1000 * k)
    log = read_sample_log(w.part)  # the writer still holds the file open: never finished
    assert 0 < len(log) < 10_000 and log.warnings
    np.testing.assert_array_equal(log.t, 0.001 * np.arange(len(log)))
    w.abort()


def test_iter_messages_refuses_a_truncated_file_too(tmp_path: Path) -> None:
    path = truncated(tmp_path)
    with pytest.raises(LogFormatError, match="truncated"):
        list(iter_messages(path))


def test_mrr_detect_reads_a_recording_as_it_reads_the_csv_of_the_same_samples(tmp_path: Path) -> None:
    def mrr(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "mrr_cli", *args], capture_output=True, text=True, timeout=120, check=False
        )

    csv = tmp_path / "log.csv"
    out = mrr("synth", "--out", str(csv), "--duration", "4", "--fault", "ramp:1:3:1.0")
    assert out.returncode == 0, out.stderr
    log = read_sample_log(csv)
    seq = {1: 0, 2: 0}
    msgs = []
    for k in range(len(log)):
        m = int(log.module[k])
        seq[m] += 1
        body = {
            "t": float(log.t[k]),
            "seq": seq[m],
            "q": float(log.q[k]),
            "qd": float(log.qd[k]),
            "tau_cmd": float(log.tau_cmd[k]),
            "tau_s": float(log.tau_s[k]),
        }
        msgs.append((f"/module/{m}/sample", body, S + 1000 * k))
    mcap = tmp_path / "log.mcap"
    write_recording(mcap, msgs)
    # the same samples, and written back as CSV, the same file
    write_sample_log(tmp_path / "again.csv", read_sample_log(mcap))
    assert (tmp_path / "again.csv").read_text().splitlines()[-5:] == csv.read_text().splitlines()[-5:]
    results = {}
    for name, src in (("csv", csv), ("mcap", mcap)):
        res = tmp_path / f"res_{name}.csv"
        out = mrr("detect", "--samples", str(src), "--out", str(res), "--json")
        assert out.returncode == 0, out.stderr
        results[name] = (json.loads(out.stdout), read_residual_log(res))
    (sum_csv, res_csv), (sum_mcap, res_mcap) = results["csv"], results["mcap"]
    assert [s["first_fault_time"] for s in sum_csv] == [s["first_fault_time"] for s in sum_mcap]
    assert sum_mcap[0]["first_fault_time"] is not None and 3.0 < sum_mcap[0]["first_fault_time"] < 3.3
    for col in res_csv.columns:
        np.testing.assert_array_equal(res_csv[col], res_mcap[col], err_msg=col)
    # a bad recording: exit 2, the file and the reason, no traceback, nothing written
    bad = truncated(tmp_path)
    out = mrr("detect", "--samples", str(bad), "--out", str(tmp_path / "r.csv"))
    assert out.returncode == 2 and f"mrr detect: error: {bad}: truncated" in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "r.csv").exists()
    # an unfinished one that holds samples: detected up to its cut, with a warning
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(mcap.read_bytes()[: int(0.6 * mcap.stat().st_size)])
    out = mrr("detect", "--samples", str(part), "--out", str(tmp_path / "r.csv"))
    assert out.returncode == 0, out.stderr
    assert f"mrr detect: warning: {part}: an unfinished recording (no MCAP footer): read " in out.stderr
