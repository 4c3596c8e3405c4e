"""Checkpoints: a restored detector continues exactly; stale or mismatched checkpoints are refused."""

from __future__ import annotations

import json
from pathlib import Path

import msgpack
import pytest

from module_agent.checkpoint import config_digest, load_checkpoint, save_checkpoint
from module_agent.core import FaultDetector
from module_agent.factory import build_detector
from module_agent.monitor import ModuleMonitor
from mrr_contract.config import default_config_path, load_detector_config, load_robot_config
from mrr_contract.errors import ConfigError
from mrr_contract.wire import DiagnosisMsg
from tests.helpers import MODEL_1, paper_params, single_module_motion


def test_restored_detector_continues_exactly() -> None:
    motion = single_module_motion(6.0, 1e-3, seed=5, jitter=0.5)
    rows = list(zip(*motion.lists(), strict=True))
    p = paper_params(theta_hat0=(0.15, 0.01, 0.02, 70.0))
    whole = FaultDetector(MODEL_1, p)
    first = FaultDetector(MODEL_1, p)
    for r in rows[:3000]:
        whole.step(*r)
        first.step(*r)
    state = json.loads(json.dumps(first.snapshot()))  # through JSON, as on disk
    second = FaultDetector(MODEL_1, p)
    second.restore(state)
    for r in rows[3000:]:
        whole.step(*r)
        second.step(*r)
        assert (second.e, second.theta_hat, second.threshold) == (whole.e, whole.theta_hat, whole.threshold)


def test_restore_refuses_a_broken_state() -> None:
    det = FaultDetector(MODEL_1, paper_params())
    state = det.snapshot()
    state["theta_hat"] = [1.0, 2.0]
    with pytest.raises(ValueError, match="theta_hat"):
        det.restore(state)


def monitor(module: int = 1) -> tuple[ModuleMonitor, str]:
    robot = load_robot_config()
    # the paper's adaptive scheme: its state (theta_hat, converging then monitoring) is what a checkpoint keeps
    cfg = load_detector_config(default_config_path("detectors/paper.yaml"), robot=robot)
    m = ModuleMonitor(module, build_detector(robot, cfg, module))
    digest = config_digest(robot.module(module).model_dump(), cfg.settings_for(module).model_dump())
    return m, digest


def feed(m: ModuleMonitor, n: int) -> None:
    for k in range(n):
        m.on_payload(
            msgpack.packb({"t": k * 1e-3, "seq": k, "q": 0.0, "qd": 0.3, "tau_cmd": 0.01, "tau_s": 0.1}), k * 1e-3
        )


def test_checkpoint_round_trip_resumes_monitoring(tmp_path: Path) -> None:
    path = tmp_path / "agent1.json"
    m, digest = monitor()
    assert load_checkpoint(path, m, "paper_two_link", digest, now=0.0, max_age=60) is False
    feed(m, 4000)  # past t_c (0.69 s for module 1): monitoring
    assert m.state == "monitoring"
    save_checkpoint(path, m, "paper_two_link", digest, stamp=100.0)
    fresh, _ = monitor()
    assert fresh.state == "converging"
    assert load_checkpoint(path, fresh, "paper_two_link", digest, now=110.0, max_age=60)
    resumed: ModuleMonitor = fresh  # another name: mypy would keep fresh.state narrowed to "converging"
    assert resumed.state == "monitoring" and resumed.samples == 4000 and resumed.last_seq == 3999
    assert resumed.detector.theta_hat == m.detector.theta_hat


@pytest.mark.parametrize(
    ("module", "robot", "digest_ok", "now", "message"),
    [
        (2, "paper_two_link", True, 110.0, "is module 1's, this agent serves module 2"),
        (1, "other_robot", True, 110.0, "this agent's is 'other_robot'"),
        (1, "paper_two_link", False, 110.0, "another module configuration or detector settings"),
        (1, "paper_two_link", True, 1000.0, "900 s old, more than --checkpoint-max-age 60 s"),
    ],
)
def test_stale_or_mismatched_checkpoints_are_refused(tmp_path: Path, module, robot, digest_ok, now, message) -> None:
    path = tmp_path / "agent1.json"
    m, digest = monitor(1)
    feed(m, 100)
    save_checkpoint(path, m, "paper_two_link", digest, stamp=100.0)
    other, other_digest = monitor(module)
    with pytest.raises(ConfigError) as info:
        load_checkpoint(path, other, robot, other_digest if digest_ok else "0" * 64, now=now, max_age=60)
    assert message in str(info.value) and str(path) in str(info.value)
    assert other.samples == 0  # left as it was


def test_a_latched_faults_diagnosis_survives_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "agent1.json"
    m, digest = monitor()
    m.fault_latched, m.detection_time, m.last_flag_t = True, 29.088, 29.4
    m.diagnosis = DiagnosisMsg(
        kind="ramp", onset=28.993, zeta=-0.388, zeta_ci=None, parameter=-0.983, explained=1.0, ended=False
    )
    save_checkpoint(path, m, "paper_two_link", digest, stamp=100.0)
    fresh, _ = monitor()
    assert load_checkpoint(path, fresh, "paper_two_link", digest, now=110.0, max_age=60)
    assert (fresh.diagnosis, fresh.last_flag_t, fresh.detection_time) == (m.diagnosis, 29.4, 29.088)
    assert fresh.health(0.0, 0.0).message.startswith("ramp since 28.993 s")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("diagnosis", {"kind": "melted"}),
        ("last_seq", -5),
        ("last_seq", 1.5),
        ("last_seq", "12"),
        # each of these once left the monitor half restored: the detector's state taken, then a field refused
        ("samples", "many"),
        ("missed", -1),
        ("rejected", {"duplicate": "three"}),
        ("fault_latched", "yes"),
        ("detection_time", [29.0]),
        ("last_flag_t", "soon"),
        ("longest_flag", -0.5),
        ("last_t", "now"),
        ("surplus", 1),
    ],
)
def test_a_broken_field_in_a_checkpoint_is_refused(tmp_path: Path, field: str, value: object) -> None:
    path = tmp_path / "agent1.json"
    m, digest = monitor()
    feed(m, 100)
    save_checkpoint(path, m, "paper_two_link", digest, stamp=100.0)
    body = json.loads(path.read_text())
    body["monitor"][field] = value
    path.write_text(json.dumps(body))
    fresh, _ = monitor()
    with pytest.raises(ConfigError, match=rf"monitor\.{field}"):
        load_checkpoint(path, fresh, "paper_two_link", digest, now=110.0, max_age=60)
    assert fresh.samples == 0 and fresh.detector.t_elapsed == 0.0 and fresh.last_seq is None
    assert not fresh.fault_latched


@pytest.mark.parametrize("broken", ["lacks", "short", "text"])
def test_a_detector_state_that_does_not_fit_is_refused_and_changes_nothing(tmp_path: Path, broken: str) -> None:
    path = tmp_path / "agent1.json"
    m, digest = monitor()
    feed(m, 100)
    save_checkpoint(path, m, "paper_two_link", digest, stamp=100.0)
    body = json.loads(path.read_text())
    state = body["detector"]
    if broken == "lacks":
        del state["theta_hat"]
    elif broken == "short":
        state["theta_hat"] = state["theta_hat"][:2]
    else:
        state["e"] = "small"
    path.write_text(json.dumps(body))
    fresh, _ = monitor()
    with pytest.raises(ConfigError, match="detector"):
        load_checkpoint(path, fresh, "paper_two_link", digest, now=110.0, max_age=60)
    assert fresh.samples == 0 and fresh.detector.t_elapsed == 0.0 and fresh.detector.n_samples == 0


def test_a_latch_resumed_without_its_flag_episode_starts_a_new_one() -> None:
    # a checkpoint of before the episodes were kept: latched, no last_flag_t; the next flags are a new episode,
    # not one as long as the run (which would make the supervisor take a neighbour's jolt for a fault of its own)
    m, _ = monitor()
    feed(m, 1500)
    m.restore_latch(True, 0.5, None, 0.0, None)
    for k in range(1500, 1600):
        m.on_payload(msgpack.packb({"t": k * 1e-3, "seq": k, "q": 0.0, "qd": 0.3, "tau_cmd": 3.0, "tau_s": 0.1}), k)
    assert m.last_flag_t is not None and m.last_flag_t >= 1.5
    assert m.longest_flag < 0.1
