"""The diagnosis on a recorded closed-loop log: the bundled example's ramp, through the shipped detector."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from module_agent.core import diagnose
from module_agent.offline import detect_log
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.logs import SampleLog, read_sample_log

EXAMPLE = Path(__file__).parents[2] / "examples" / "two_link_ramp_fault.csv.gz"


def test_the_example_logs_ramp_is_diagnosed_with_its_onset_and_rate() -> None:
    # the example: a ramp of 1 Nm/s on joint 1's output from t = 29 s (scenarios/paper_ramp_joint1.yaml)
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    log = read_sample_log(EXAMPLE)
    rows, summaries = detect_log(log, robot, cfg)
    first = {s.module: s for s in summaries}[1].first_fault_time
    assert first is not None
    idx = log.rows_of(1)
    res = np.asarray(rows)[idx]
    s = cfg.settings_for(1)
    d = diagnose(res[:, 0], res[:, 2], log.tau_cmd[idx], s.alpha, s.beta, first)
    assert d.kind == "ramp"
    assert abs(d.onset - 29.0) <= 0.02  # flagged 88 ms after the onset; the onset itself within 20 ms
    assert d.parameter == pytest.approx(-1.0, rel=0.05)  # the output lacks 1 Nm/s x (t - 29 s)
    assert not d.ended  # the example's ramp lasts to the end of the log


@pytest.mark.parametrize("start", [10.0, 26.0])
def test_a_detector_started_mid_log_settles_within_its_settle_time(start: float) -> None:
    # what warm_up_note says of a log that begins mid-run: after settle_time(beta) the residual is the one of a
    # detector that ran from the log's start, to 1e-3 of rho_c (measured: 0.22-0.35 s at beta = 10/s)
    from module_agent.core import settle_time
    from module_agent.factory import detector_maker
    from module_agent.replay import detect_table

    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    log = read_sample_log(EXAMPLE)
    for mid in log.module_ids:
        idx = log.rows_of(mid)
        t, qd, tau_s, tau_cmd = log.t[idx], log.qd[idx], log.tau_s[idx], log.tau_cmd[idx]
        full, summary = detect_table(detector_maker(robot, cfg, mid), mid, t, qd, tau_s, tau_cmd)
        k = int(np.searchsorted(t, start))
        tail, _ = detect_table(detector_maker(robot, cfg, mid), mid, t[k:], qd[k:], tau_s[k:], tau_cmd[k:])
        settled = t[k:] >= start + settle_time(cfg.settings_for(mid).beta)
        assert np.max(np.abs(full[2, k:] - tail[2])[settled]) < 1e-3 * summary.rho_c
        # and not before: the note is about something real
        assert np.max(np.abs(full[2, k:] - tail[2])[~settled]) > 1e-3 * summary.rho_c


def test_the_summary_says_when_a_diagnosis_looks_back_past_the_logs_start() -> None:
    robot = load_robot_config()
    cfg = load_detector_config(robot=robot)
    log = read_sample_log(EXAMPLE)
    whole = {s.module: s for s in detect_log(log, robot, cfg)[1]}[1]
    assert whole.diagnosis is not None and whole.diagnosis_note == ""  # 29 s of samples before the flag
    keep = log.t >= 26.0  # a recording started mid-run
    late = SampleLog(
        "late", log.t[keep], log.module[keep], log.q[keep], log.qd[keep], log.tau_cmd[keep], log.tau_s[keep]
    )
    s = {s.module: s for s in detect_log(late, robot, cfg)[1]}[1]
    assert s.first_fault_time is not None and s.first_fault_time == whole.first_fault_time
    assert s.diagnosis_note.startswith(f"the samples start {s.first_fault_time - s.t_start:.2f} s before the flag")
    assert "first 0.5 s are the filters warming up" in s.diagnosis_note
