"""The paper's Section IV experiments, end to end: each fault detected on its joint only."""

from __future__ import annotations

import json

import pytest

from experiments.paper import reproduce
from mrr_contract.logs import read_sample_log


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    records = reproduce(out, figures=True)
    return out, records


def test_six_faults_detected_on_the_faulty_joint_only(results) -> None:
    _, records = results
    runs = {r.run for r in records}
    assert len(runs) == 7 and "fault_free" in runs
    assert sum(r.fault == "none" for r in records) == 2
    for r in records:
        assert r.false_alarms_before_onset == 0, r
        if r.faulty_module is None:
            # the fault-free run: never flagged at all (its false alarms count the whole run)
            assert r.onset is None and not r.detected, r
        elif r.module != r.faulty_module:
            assert not r.detected, r
        else:
            assert r.detected, r
            # within the paper's window: the runs end 1.5 s after the onset
            assert 0.0 <= r.delay < 1.5, r


def test_outputs_are_written(results) -> None:
    out, records = results
    data = json.loads((out / "results.json").read_text())
    assert len(data) == len(records) == 14
    keys = {"run", "fault", "faulty_module", "module", "detected", "detection_time", "delay"}
    assert keys | {"false_alarms_before_onset", "max_abs_e_before_onset"} <= set(data[0])
    assert "| run | fault |" in (out / "results.md").read_text()
    for run in {r.run for r in records}:
        png = out / f"{run}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        log = read_sample_log(out / "logs" / f"{run}.csv.gz")  # the format mrr detect reads
        assert log.module_ids == [1, 2] and len(log) == 2 * 30501
