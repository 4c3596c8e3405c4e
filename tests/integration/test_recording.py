"""mrr record and mrr replay against real services: the recording holds what the bus carried, and detects alike."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from mrr_contract.channels import SUPERVISOR_HEALTH_TOPIC, message_class
from mrr_contract.client import NoAnswerError, SimClient
from mrr_contract.config import default_config_path
from mrr_contract.logs import SampleLog, read_residual_log, read_sample_log, write_sample_log
from mrr_contract.recording import iter_messages, read_mcap_recording
from tests.integration.conftest import module_view, wait_until

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "two_link_ramp_fault.csv.gz"
ROBOT_PLUS = str(default_config_path("robots/paper_two_link_plus.yaml"))
DETECTOR_PLUS = str(default_config_path("detectors/paper_two_link_plus.yaml"))


def mrr(*args: str) -> subprocess.CompletedProcess[str]:
    """An offline ``mrr`` command (no Zenoh options)."""
    return subprocess.run(
        [sys.executable, "-m", "mrr_cli", *args], capture_output=True, text=True, timeout=60, check=False
    )


def detect(samples: Path, out: Path, *extra: str) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    res = mrr("detect", "--samples", str(samples), "--out", str(out), "--json", *extra)
    assert res.returncode == 0, res.stderr
    log = read_residual_log(out)
    return json.loads(res.stdout), dict(log.columns)


def log_text(services: Any, name: str) -> str:
    path = services.tmp / f"{name}.log"
    return path.read_text(errors="replace") if path.exists() else ""


class Collector:
    """A test session's subscriber that keeps every decoded payload on a key expression."""

    def __init__(self, session: Any, key: str) -> None:
        self.items: list[tuple[str, dict[str, Any]]] = []
        self._lock = threading.Lock()

        def on(sample: Any) -> None:
            with self._lock:
                self.items.append((str(sample.key_expr), msgpack.unpackb(sample.payload.to_bytes())))

        self.sub = session.declare_subscriber(key, on)

    def snapshot(self) -> list[tuple[str, dict[str, Any]]]:
        with self._lock:
            return list(self.items)


def test_a_recording_of_the_live_robot_detects_as_its_agents_did_and_as_its_csv(services, tmp_path: Path) -> None:
    robot = ["--robot", ROBOT_PLUS]
    services.router()
    services.supervisor("--expect", "1,2", *robot)
    for m in (1, 2):
        services.agent(m, *robot, "--detector", DETECTOR_PLUS)
    out = tmp_path / "run.mcap"
    recorder = services.start("record", "record", "--out", str(out), *robot, "--connect", services.endpoint)
    # everyone listens before the first sample: the agents and the recording see the same samples
    wait_until(lambda: services.agent_status(1) and services.agent_status(2), 25, interval=0.2)
    wait_until(lambda: "recording mrr/paper_two_link/**" in log_text(services, "record"), 15)
    sim_proc = services.start("sim", "sim", *robot, "--modules", "2", "--duration", "6", "--connect", services.endpoint)
    sim = SimClient(services.session(), timeout=1.0)

    def scheduled() -> bool:
        try:
            sim.inject(1, "ramp", at=3.5, rate=1.0)
        except NoAnswerError:
            return False
        return True

    wait_until(scheduled, 20, interval=0.2)
    assert sim_proc.wait(timeout=30) == 0

    def settled() -> bool:
        # the agents have taken every sample (their counts stand still): their last residuals are on their way
        before = [services.agent_health(m) for m in (1, 2)]
        time.sleep(0.3)
        after = [services.agent_health(m) for m in (1, 2)]
        return all(
            a is not None and b is not None and a.samples == b.samples for a, b in zip(before, after, strict=True)
        )

    wait_until(settled, 20, interval=0.1)
    time.sleep(0.5)  # and through the router to the recorder
    services.group.stop("record", signal.SIGINT)  # Ctrl-C: the file is finished
    assert recorder.returncode == 0, log_text(services, "record")
    [summary] = [line for line in log_text(services, "record").splitlines() if line.startswith("mrr record: ")]
    assert "/module/1/sample" in summary and "/supervisor/health" in summary
    assert out.exists() and not (tmp_path / "run.mcap.part").exists()

    # the samples, and per module the residuals the live agents published for them
    rec = read_mcap_recording(out)
    log = rec.samples
    assert log.module_ids == [1, 2] and rec.metadata["mrr"]["robot"] == "paper_two_link"
    residuals: dict[int, list[dict[str, Any]]] = {1: [], 2: []}
    last_health: dict[int, dict[str, Any]] = {}
    topics: dict[str, int] = {}
    for msg in iter_messages(out):
        # what Foxglove reads: JSON on a JSON-schema channel, each message its topic's
        assert msg.message_encoding == "json" and msg.schema_name.startswith("mrr.")
        cls = message_class(msg.topic)
        assert cls is not None, msg.topic  # nothing rejected
        cls.model_validate_json(msg.data)
        topics[msg.topic] = topics.get(msg.topic, 0) + 1
        value = msg.json()
        if msg.topic.endswith("/residual"):
            residuals[value["module"]].append(value)
        elif msg.topic.startswith("/module/") and msg.topic.endswith("/health"):
            last_health[value["module"]] = value
    assert {"/module/1/health", "/sim/topology", "/supervisor/event", SUPERVISOR_HEALTH_TOPIC} <= set(topics)
    for m in (1, 2):
        rows = log.rows_of(m)
        assert len(rows) > 5000  # 6 s at 1 kHz
        assert [(r["seq"], r["t"]) for r in residuals[m]] == list(
            zip(rec.seq[rows].tolist(), log.t[rows].tolist(), strict=True)
        )
    with open(out, "rb") as f:
        from mcap.reader import make_reader

        summary_record = make_reader(f).get_summary()
        assert summary_record is not None
        assert {s.encoding for s in summary_record.schemas.values()} == {"jsonschema"}

    # mrr detect on the recording: the agents' residuals (one detector), to the residual log's 9 digits
    found, res = detect(out, tmp_path / "res_mcap.csv", *robot, "--detector", DETECTOR_PLUS)
    for m in (1, 2):
        mine = res["module"] == m
        live = residuals[m]
        np.testing.assert_allclose(res["t"][mine], [r["t"] for r in live], rtol=0, atol=1e-12)  # 15 digits
        np.testing.assert_allclose(res["e"][mine], [r["e"] for r in live], rtol=1e-8, atol=1e-13)
        np.testing.assert_allclose(res["threshold"][mine], [r["threshold"] for r in live], rtol=1e-8, atol=1e-13)
        np.testing.assert_array_equal(res["fault"][mine], [float(r["fault"]) for r in live])
        de = np.abs(res["e"][mine] - np.array([r["e"] for r in live])).max()
        dthr = np.abs(res["threshold"][mine] - np.array([r["threshold"] for r in live])).max()
        flags = int(res["fault"][mine].sum())
        print(
            f"module {m}: {len(live)} residuals, {flags} flagged; detect on the recording vs live: "
            f"{de=:.3g} {dthr=:.3g}"
        )
    # in full precision, what mrr detect computes (module_agent.offline) is what the agents published
    from module_agent.offline import detect_log
    from mrr_contract.config import load_detector_config, load_robot_config

    robot_cfg = load_robot_config(ROBOT_PLUS)
    detected, _ = detect_log(log, robot_cfg, load_detector_config(DETECTOR_PLUS, robot=robot_cfg))
    for m in (1, 2):
        mine_rows = [r for r in detected if r[1] == m]
        exact = [(r[2], r[3], bool(r[4])) for r in mine_rows]
        assert exact == [(r["e"], r["threshold"], r["fault"]) for r in residuals[m]]
    first = {s["module"]: s["first_fault_time"] for s in found}
    assert first[2] is None and first[1] is not None and 3.5 < first[1] < 3.8
    assert last_health[1]["fault_latched"] and last_health[1]["detection_time"] == first[1]

    # the same samples as CSV: the same residuals
    csv = tmp_path / "run.csv"
    write_sample_log(csv, log)
    found_csv, res_csv = detect(csv, tmp_path / "res_csv.csv", *robot, "--detector", DETECTOR_PLUS)
    assert [s["first_fault_time"] for s in found_csv] == [s["first_fault_time"] for s in found]
    np.testing.assert_array_equal(res_csv["t"], res["t"])
    np.testing.assert_array_equal(res_csv["fault"], res["fault"])
    for col in ("e", "threshold", "tau_f", "tau_f_hat"):
        np.testing.assert_allclose(res_csv[col], res[col], rtol=1e-7, atol=1e-10, err_msg=col)
        print(f"{col}: CSV vs MCAP max difference {abs(res_csv[col] - res[col]).max():.3g}")
    print(summary)

    # and replayed, as fast as it goes, under another robot's name: every sample with its recorded seq, in order
    collector = Collector(services.session(), "mrr/replayed/module/*/sample")
    replay = services.cli("replay", "--samples", str(out), "--fast", "--robot-name", "replayed")
    assert replay.returncode == 0, replay.stderr
    assert f"mrr replay: {len(log)} samples of module(s) [1, 2]" in replay.stderr
    wait_until(lambda: len(collector.snapshot()) >= len(log), 10)
    got = collector.snapshot()
    for m in (1, 2):
        mine = [v for k, v in got if k == f"mrr/replayed/module/{m}/sample"]
        rows = log.rows_of(m)
        assert [v["seq"] for v in mine] == rec.seq[rows].tolist()
        assert [v["t"] for v in mine] == log.t[rows].tolist()
    collector.sub.undeclare()


def test_a_replayed_log_is_detected_live_as_mrr_detect_does_on_the_same_rows(services, tmp_path: Path) -> None:
    services.router()
    services.supervisor("--expect", "1")
    services.agent(1)
    wait_until(lambda: services.agent_status(1), 25, interval=0.2)
    session = services.session()
    samples = Collector(session, "mrr/paper_two_link/module/*/sample")
    topology = Collector(session, "mrr/paper_two_link/sim/topology")
    t0 = time.monotonic()
    out = services.cli(
        "replay", "--samples", str(EXAMPLE), "--from", "27", "--to", "31", "--speed", "2", "--modules", "1"
    )
    wall = time.monotonic() - t0
    assert out.returncode == 0, out.stderr

    # the rows replayed: module 1's from t = 27 s to the log's end (30.5 s)
    full = read_sample_log(EXAMPLE)
    rows = full.rows_of(1)
    rows = rows[full.t[rows] >= 27.0]
    n = len(rows)
    assert f"mrr replay: {n} samples of module(s) [1] (t = 27.000 to 30.500 s)" in out.stderr
    assert "ms behind schedule" in out.stderr
    assert wall > 3.5 / 2  # paced: 3.5 s of samples at twice real time
    wait_until(lambda: len(samples.snapshot()) >= n, 10)
    got = samples.snapshot()
    assert {k for k, _ in got} == {"mrr/paper_two_link/module/1/sample"}
    assert [v["seq"] for _, v in got] == list(range(1, n + 1))  # in order, none lost
    assert [v["t"] for _, v in got] == full.t[rows].tolist()
    assert [v["q"] for _, v in got] == full.q[rows].tolist()
    tops = [v for _, v in topology.snapshot()]
    assert len(tops) >= 2 and all(v == {"modules": [1], "unplugged": []} for v in tops)  # at the start, each second

    # mrr detect on the same rows flags where the live agent did
    cut = SampleLog(
        "cut", full.t[rows], full.module[rows], full.q[rows], full.qd[rows], full.tau_cmd[rows], full.tau_s[rows]
    )
    write_sample_log(tmp_path / "cut.csv", cut)
    found, _ = detect(tmp_path / "cut.csv", tmp_path / "res.csv")
    flagged = found[0]["first_fault_time"]
    assert flagged is not None and abs(flagged - 29.088) < 0.02  # the paper's ramp at 29 s

    def latched() -> dict[str, Any] | None:
        h = services.agent_health(1)
        return h.model_dump() if h is not None and h.fault_latched and h.samples == n else None

    h = wait_until(latched, 10)
    assert h["detection_time"] == flagged and h["missed"] == 0 and not any(h["rejected"].values())
    v = wait_until(lambda: (v := module_view(services.status(), 1)) and v["fault_latched"] and v, 10)
    assert v["level"] == 2 and v["detection_time"] == flagged and v["consequential_of"] is None
    samples.sub.undeclare()
    topology.sub.undeclare()


def test_replay_refuses_what_it_cannot_replay_naming_the_option(tmp_path: Path) -> None:
    cases = [
        (["--modules", "3"], "--modules: module(s) [3] not in"),
        (["--from", "40"], "--from/--to: no sample with t >= 40 s"),
        (["--from", "5", "--to", "4"], "--from 5 is after --to 4"),
    ]
    for extra, message in cases:
        out = mrr("replay", "--samples", str(EXAMPLE), *extra, "--connect", "tcp/127.0.0.1:9")
        assert out.returncode == 2 and message in out.stderr, (extra, out.stderr)
    out = mrr("replay", "--samples", str(tmp_path / "nope.mcap"), "--connect", "tcp/127.0.0.1:9")
    assert out.returncode == 2 and "nope.mcap: cannot read" in out.stderr
    out = mrr("record", "--out", str(tmp_path / "run.csv"), "--connect", "tcp/127.0.0.1:9")
    assert out.returncode == 2 and "an MCAP recording's name ends in .mcap" in out.stderr
