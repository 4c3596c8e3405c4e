"""The diagnosis on a recorded closed-loop log: the bundled example's ramp, through the shipped detector."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from module_agent.core import diagnose
from module_agent.offline import detect_log
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.logs import read_sample_log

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
