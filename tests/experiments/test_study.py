"""A small study end to end: draw, calibration, report runs in a spawned worker, resume, the report."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.diagnosis import attribute_records
from experiments.report import write_report
from experiments.study import run_study
from mrr_contract.config import load_detector_config, load_robot_config
from mrr_contract.errors import StudyError
from mrr_contract.kinds import DIAGNOSED_KINDS
from mrr_contract.study import load_study_config

SMALL = """
name: small
seed: 5
calibration_runs: 2
calibration_duration: 10.0
fault_free_hours: 0.006
fault_free_duration: 20.0
fault_duration: 10.0
margins: [0.8, 1.0, 1.5]
robots:
  paper_two_link:
    robot: robots/paper_two_link.yaml
    payload: {probability: 0.5, mass: {low: 0.05, high: 0.2}, modules: [2], com: [0.25, 0.0, 0.0]}
    mismatch: {coulomb: 0.03, load: 0.03}
    fault_runs: 6
faults:
  sizes: {free_swing: [1.0], bias: [1.0]}
  onset: {low: 6.0, high: 7.0}
candidates:
  paper: {}
  fixed_model: {settings: {detector: fixed_model, theta_hat0_scale: [1, 1, 1, 1]}}
  momentum: {settings: {detector: momentum, theta_hat0_scale: [1, 1, 1, 1]}}
  bounded: {settings: {detector: bounded, theta_hat0_scale: [1, 1, 1, 1], uncertainty: 0.3, threshold: fixed}}
"""


@pytest.fixture(scope="module")
def study_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    (folder / "small.yaml").write_text(SMALL)
    study = load_study_config(folder / "small.yaml")
    messages: list[str] = []
    results = run_study(study, folder / "out", jobs=1, progress=messages.append)
    return study, folder, results, messages


def test_the_study_writes_its_draw_calibration_runs_and_results(study_run) -> None:
    _, folder, results, messages = study_run
    out = folder / "out"
    draw = json.loads((out / "draw.json").read_text())
    assert draw["study"]["seed"] == 5 and len(draw["runs"]) == 2 + 2 + 6
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["id"] for r in records) == sorted(r["id"] for r in draw["runs"] if r["role"] != "calibration")
    assert results["runs"] == {
        "calibration": 2, "fault_free": 2, "fault": 6, "two_faults": 0, "commissioning": 0, "diverged": []
    }  # fmt: skip
    # every candidate calibrated, its file usable by `mrr detect`
    for name in ("paper", "fixed_model", "momentum", "bounded"):
        cfg = load_detector_config(out / "calibration" / f"paper_two_link.{name}.yaml")
        assert all(cfg.settings_for(m).rho_c for m in (1, 2))
        # with how it did on the runs it did not see
        assert cfg.calibration is not None and set(cfg.calibration.holdout) == {1, 2}
        assert all(h.runs == 8 for h in cfg.calibration.holdout.values())
    figures = results["figures"]["paper_two_link"]
    assert set(figures) == {"paper", "fixed_model", "momentum", "bounded"}
    for f in figures.values():
        assert f["fault_runs"] + f["fault_runs_without_effect"] == 6
        assert len(f["roc"]) == 3 and f["monitored_hours"] > 0
        # the faults here are full-size free swings and biases of tau_ref: each detector sees most
        assert f["detection_rate"] >= 0.5
    # at matched false-alarm rates: one point per target, each on the same fault runs as the figures count
    matched = results["matched"]["paper_two_link"]["in class"]
    assert [p["target"] for p in matched["points"]] == [0.0, 0.5, 1.5]
    for point in matched["points"]:
        for name, d in point["detectors"].items():
            assert d is None or d["fault_runs"] == figures[name]["fault_runs"]
    # never the chain-level observer
    assert results["recommended"]["paper_two_link"]["name"] in {"paper", "fixed_model", "bounded"}
    assert any("calibrating" in m for m in messages) and any("8/8 runs" in m for m in messages)


def test_the_smallest_step_of_the_bounded_detector_counts_its_computed_bound(study_run) -> None:
    # eq (31): the threshold is rho_c + b(t), so the smallest visible step is (rho_c + b) beta / alpha, not
    # rho_c beta / alpha as for the dead zone; comparing it with the others' on rho_c alone would flatter it
    _, folder, _, _ = study_run
    out = folder / "out"
    cfg = load_detector_config(out / "calibration" / "paper_two_link.bounded.yaml")
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    faulty = [r for r in records if r["fault"] is not None and r["effect"] is not None]
    assert faulty
    for rec in faulty:
        m = rec["fault"]["module"]
        s = cfg.settings_for(m)
        assert s.rho_c is not None
        plain = s.rho_c * s.beta / s.alpha
        assert rec["detectors"]["bounded"]["min_step"][str(m)] > plain
        other = load_detector_config(out / "calibration" / "paper_two_link.fixed_model.yaml").settings_for(m)
        assert other.rho_c is not None
        assert rec["detectors"]["fixed_model"]["min_step"][str(m)] == pytest.approx(
            other.rho_c * other.beta / other.alpha
        )


def test_a_second_run_resumes_and_recomputes_nothing(study_run) -> None:
    study, folder, results, _ = study_run
    out = folder / "out"
    before = (out / "runs.jsonl").read_text()
    again: list[str] = []
    second = run_study(study, out, jobs=1, progress=again.append)
    assert (out / "runs.jsonl").read_text() == before
    assert any("resuming: 8 of 8" in m for m in again)
    assert second["figures"] == results["figures"]
    # its report says that the work was done before, not that the study took this session's second
    assert results["resumed_runs"] == 0 and second["resumed_runs"] == 8
    assert second["worker_seconds"] == pytest.approx(results["worker_seconds"])


@pytest.mark.parametrize("cut", ["in the middle", "before its newline"])
def test_a_run_cut_short_is_done_again(study_run, tmp_path: Path, cut: str) -> None:
    study, folder, results, _ = study_run
    out = tmp_path / "out"
    src = folder / "out"
    for name in ("draw.json", "calibration.json"):
        (out / name).parent.mkdir(exist_ok=True)
        (out / name).write_text((src / name).read_text())
    lines = (src / "runs.jsonl").read_text().splitlines()
    # the first record whole, the second cut by a stop: in the middle, or whole but for its newline (it parses,
    # and the next record would be written onto its line)
    second = lines[1][: len(lines[1]) // 2] if cut == "in the middle" else lines[1]
    (out / "runs.jsonl").write_text(lines[0] + "\n" + second)
    again = run_study(study, out, jobs=1)
    assert sorted(json.loads(x)["id"] for x in (out / "runs.jsonl").read_text().splitlines()) == sorted(
        json.loads(x)["id"] for x in lines
    )
    assert again["figures"] == results["figures"]


def test_a_calibration_without_its_draw_is_not_trusted(study_run, tmp_path: Path) -> None:
    # a calibration.json left without draw.json cannot be told to be this study's: it is made again
    study, folder, results, _ = study_run
    out = tmp_path / "out"
    out.mkdir()
    good = json.loads((folder / "out" / "calibration.json").read_text())
    stale = json.loads(json.dumps(good))
    stale["paper_two_link"]["configs"]["paper"]["modules"]["1"]["rho_c"] = 1e3  # would blind module 1
    (out / "calibration.json").write_text(json.dumps(stale))
    again = run_study(study, out, jobs=1)
    redone = json.loads((out / "calibration.json").read_text())
    assert (
        redone["paper_two_link"]["configs"]["paper"]["modules"] == good["paper_two_link"]["configs"]["paper"]["modules"]
    )
    assert again["figures"] == results["figures"]


def test_another_study_in_the_same_folder_is_refused(study_run) -> None:
    study, folder, _, _ = study_run
    with pytest.raises(StudyError, match="holds another study"):
        run_study(study.model_copy(update={"seed": 6}), folder / "out", jobs=1)


def test_mrr_evaluate_writes_the_report_from_the_finished_study(study_run) -> None:
    _, folder, _, _ = study_run
    cmd = [sys.executable, "-m", "mrr_cli", "evaluate", "--study", str(folder / "small.yaml"), "--out"]
    res = subprocess.run([*cmd, str(folder / "out")], capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert "false alarms/h" in res.stdout and "paper_two_link: best per-module detector" in res.stdout
    report = (folder / "out" / "report.md").read_text()
    assert "## Detectors side by side" in report and "| paper_two_link | paper |" in report
    assert "### At matched false-alarm rates (in class;" in report and "| <= 0.5 / h |" in report
    assert "resumed 8 report runs done before" in report  # the study ran in the fixture
    assert "## Diagnosis" in report and "| paper_two_link | bounded |" in report.split("## Diagnosis")[1]
    # the onset intervals' coverage per kind, with its interval
    intervals = report.split("### Onset intervals")[1].split("###")[0]
    assert "| paper_two_link | bounded |" in intervals and "% of " in intervals
    for fig in ("roc", "detection_vs_size", "delay_vs_size", "confusion", "diagnosis_kinds"):
        assert (folder / "out" / "figures" / f"{fig}.png").stat().st_size > 10_000
    bad = subprocess.run(
        [*cmd, str(folder / "other"), "--robots", "nope"], capture_output=True, text=True, timeout=60, check=False
    )
    assert bad.returncode == 2 and "no robot ['nope']" in bad.stderr


def test_the_fault_runs_are_diagnosed_and_attributed_as_live(study_run) -> None:
    _, folder, results, _ = study_run
    records = [json.loads(line) for line in (folder / "out" / "runs.jsonl").read_text().splitlines()]
    faults = [r for r in records if r["fault"] is not None and not r["diverged"]]
    for rec in faults:
        # every per-module detector is diagnosed; the chain's momentum observer (its residual is not eq (18)'s
        # filter) is not
        assert {n for n, d in rec["detectors"].items() if "diagnosis" in d} == {"paper", "fixed_model", "bounded"}
        own = rec["detectors"]["bounded"]["diagnosis"].get(str(rec["fault"]["module"]))
        if own and "detected" in own:
            assert own["consequential_of"] is None and own["kind"] in DIAGNOSED_KINDS
    d = results["diagnosis"]["paper_two_link"]["bounded"]
    assert d["diagnosed"] >= 3 and d["faulty"]["all"]["consequential"] == 0
    # full-size free swings and biases of tau_ref: most are told right
    assert d["kind_accuracy"] >= 0.5


COMMISSIONED = """
name: commissioned
seed: 7
calibration_runs: 2
calibration_duration: 10.0
fault_free_hours: 0.006
fault_free_duration: 20.0
fault_duration: 10.0
margins: [0.8, 1.0, 1.5]
robots:
  paper_two_link:
    robot: robots/paper_two_link.yaml
    mismatch: {coulomb: 0.03, load: 0.03}
    fault_runs: 4
    instances: 1                  # of each condition: instance 0 in class, instance 1 with a harmonic drive's ripple
    conditions: {in class: {}, ripple: {ripple: {wave_generator: 0.1, output: 0.05}}}
    commissioning: {duration: 20.0, harmonics: 3}
faults:
  sizes: {bias: [1.0]}
  onset: {low: 6.0, high: 7.0}
candidates:
  adaptive: {settings: {theta_hat0_scale: [1, 1, 1, 1]}}
  bounded: {settings: {detector: bounded, theta_hat0_scale: [1, 1, 1, 1], uncertainty: 0.3, threshold: fixed}}
"""


@pytest.mark.slow
def test_each_instance_is_commissioned_then_calibrated_on_its_own_runs(tmp_path) -> None:
    """Two instances of the two-link arm, each its own truth (viscous friction drawn 20 % about the file's), one in
    class and one with ripple: each gets the robot file identified from its own excitation, its detectors calibrated
    on its own runs with that file, and the report pools their runs; the matched rates come per condition and
    pooled. The identified B within 2 % of the drawn truth (seen within 0.02 % in class; ripple of 0.2 Fc moved it
    by 0.1 % in the identification benchmark), where the shipped file is up to 20 % off it."""
    (tmp_path / "c.yaml").write_text(COMMISSIONED)
    study = load_study_config(tmp_path / "c.yaml")
    messages: list[str] = []
    out = tmp_path / "out"
    results = run_study(study, out, jobs=1, progress=messages.append)
    units = ["paper_two_link#0", "paper_two_link#1"]
    assert sorted(results["commissioning"]) == units and sorted(results["calibration"]) == units
    assert results["runs"]["commissioning"] == 4 and results["runs"]["calibration"] == 4
    shipped = load_robot_config(study.robots["paper_two_link"].robot)
    for k, unit in enumerate(units):
        path = out / "commissioning" / f"paper_two_link.{k}.yaml"
        robot = load_robot_config(path)
        for m, found in zip(shipped.modules, robot.modules, strict=True):
            drawn = results["commissioning"][unit]["modules"][str(m.id)]["B"]
            assert found.friction.B == pytest.approx(drawn["value"])
            assert drawn["value"] == pytest.approx(drawn["truth"], rel=0.02), (unit, m.id)
            assert found.identification is not None
            assert found.identification.sources[0].startswith(f"{unit}/excitation")
        cal = results["calibration"][unit]
        assert cal["model"] == str(path)
        assert cal["runs"] == [f"paper_two_link/calibration/{j:04d}" for j in range(k, 4, 2)]
        assert (out / "calibration" / f"paper_two_link.{k}.adaptive.yaml").exists()
    # the two instances' truths differ, and so do their identified files
    b = [results["commissioning"][u]["modules"]["1"]["B"]["value"] for u in units]
    assert b[0] != pytest.approx(b[1], rel=1e-3)
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert {(r["instance"], r["condition"]) for r in records} == {(0, "in class"), (1, "ripple")}
    # each run scored with its own instance's calibration: the smallest detectable step is that unit's rho_c
    # through eq (35)'s gain alpha / beta (the two instances' rho_c differ, so a swap would show)
    configs = [load_detector_config(out / "calibration" / f"paper_two_link.{k}.adaptive.yaml") for k in (0, 1)]
    assert configs[0].settings_for(1).rho_c != pytest.approx(configs[1].settings_for(1).rho_c, rel=1e-3)
    for r in records:
        s = configs[r["instance"]].settings_for(1)
        assert s.rho_c is not None
        assert r["detectors"]["adaptive"]["min_step"]["1"] == pytest.approx(s.rho_c * s.beta / s.alpha)
    assert set(results["matched"]["paper_two_link"]) == {"in class", "ripple", "all conditions"}
    assert results["figures"]["paper_two_link"]["adaptive"]["fault_runs"] == 4
    assert any("commissioning 2 robot instance(s)" in m for m in messages)
    report = write_report(results, out, "mrr evaluate", figures=False).read_text()
    assert "### Commissioning" in report and "### Calibration of paper_two_link#1" in report


def test_a_timing_truth_is_refused_before_anything_runs(tmp_path) -> None:
    text = COMMISSIONED.replace(
        "conditions: {in class: {}, ripple: {ripple: {wave_generator: 0.1, output: 0.05}}}",
        "conditions: {in class: {}, stamps: {timing: {jitter: 1.0e-5}}}",
    )
    (tmp_path / "t.yaml").write_text(text)
    with pytest.raises(StudyError, match=r"paper_two_link \(stamps\): the draw has the timing truth"):
        run_study(load_study_config(tmp_path / "t.yaml"), tmp_path / "out", jobs=1)
    assert not (tmp_path / "out" / "commissioning.json").exists()


def test_a_folder_written_before_the_study_file_grew_a_field_is_still_that_study() -> None:
    from experiments.study import _same_study, _study_identity

    identity = _study_identity(load_study_config())
    # as written before instances, commissioning and conditions existed: those keys absent
    old = json.loads(json.dumps(identity))
    for entry in old["robots"].values():
        for key in ("instances", "commissioning", "conditions"):
            assert entry.pop(key) is None
        assert entry.pop("two_fault_runs") == 0  # a field with a default that is not None
    del old["faults"]["second_after"]
    assert _same_study(old, identity)
    assert not _same_study({**old, "seed": old["seed"] + 1}, identity)
    assert not _same_study(None, identity)


def test_the_studys_floor_on_rho_c_is_every_candidates(tmp_path) -> None:
    from experiments.draw import draw_study
    from experiments.study import _calibrate, _CalibratedUnit, _CalibrationTask, candidate_configs

    text = SMALL.replace("margins: [0.8, 1.0, 1.5]", "margins: [0.8, 1.0, 1.5]\nrho_floor: 0.01")
    (tmp_path / "f.yaml").write_text(text.replace("calibration_duration: 10.0", "calibration_duration: 3.0"))
    study = load_study_config(tmp_path / "f.yaml")
    specs = [s for s in draw_study(study) if s.role == "calibration"]
    candidates = {k: v for k, v in candidate_configs(study).items() if k in ("paper", "fixed_model", "bounded")}
    key = "paper_two_link"
    (got,) = _calibrate(
        _CalibrationTask(key, study.robots[key].robot, [_CalibratedUnit(key, specs)], study, candidates)
    )
    # every candidate's |e| stays far below 10 mNm on this arm (rho_c 0.2-1 mNm without the floor): each sits on it
    for name, cfg in got["configs"].items():
        for m in ("1", "2"):
            assert cfg["modules"][m]["rho_c"] == pytest.approx(0.01, rel=1e-3), name


def test_the_report_says_which_identified_values_were_refused() -> None:
    from experiments.report import _commissioning_section

    cell = {"value": 1.1, "truth": 1.0, "std_error": 0.05, "refused": False}
    kept = {"value": 0.9, "truth": 1.0, "std_error": 0.0, "refused": True}
    params = {n: cell for n in ("rotor_inertia", "Fc", "Fs", "Ftau")} | {"B": kept}
    results = {"commissioning": {"arm#0": {"robot": "arm", "condition": "lugre", "modules": {"1": params}}}}
    text = "\n".join(_commissioning_section(results, "arm"))
    # 10 % off, 2 standard errors; the refused B is the file's value, 10 % under the truth, with no z
    assert "| arm#0 (lugre) | 1 | +10.00 % (+2.0) | refused (the file's value: -10.00 %) |" in text
    assert _commissioning_section(results, "other") == []


@pytest.mark.slow
def test_two_fault_runs_are_diagnosed_against_both_faults_and_attributed(tmp_path) -> None:
    """The study's own two-fault runs: each record holds both faults, each faulty module that flagged is diagnosed
    against its own fault (its effective onset at or after its own onset), and the attribution is scored apart from
    the single-fault runs'; the detection figures leave the two-fault runs out."""
    text = SMALL.replace("    fault_runs: 6\n", "    fault_runs: 6\n    two_fault_runs: 4\n")
    text = text.replace(
        "  onset: {low: 6.0, high: 7.0}", "  onset: {low: 5.0, high: 6.0}\n  second_after: {low: 0.0, high: 3.0}"
    )
    (tmp_path / "two.yaml").write_text(text)
    study = load_study_config(tmp_path / "two.yaml")
    results = run_study(study, tmp_path / "out", jobs=1)
    assert results["runs"]["two_faults"] == 4
    records = [json.loads(line) for line in (tmp_path / "out" / "runs.jsonl").read_text().splitlines()]
    two = [r for r in records if r["role"] == "two_faults"]
    assert len(two) == 4 and all(r["second"]["module"] != r["fault"]["module"] for r in two)
    checked = 0
    for r in two:
        for det in r["detectors"].values():
            for f in (r["fault"], r["second"]):
                mine = (det.get("diagnosis") or {}).get(str(f["module"]))
                if mine and mine.get("effective_onset") is not None:
                    assert mine["effective_onset"] >= f["onset"] - 1e-9
                    checked += 1
    assert checked > 0
    for name, by in results["attribution"]["paper_two_link"].items():
        # the rule as it ships and the rule before issue 21, on the same alarms
        assert set(by) == {"single", "two_faults", "single_before", "two_faults_before"}, name
        assert by["two_faults"]["runs"] == by["two_faults_before"]["runs"] == 4
        assert by["single"]["runs"] == by["single_before"]["runs"] == 6
    intervals = [
        mine
        for r in records
        if r["fault"] is not None
        for det in r["detectors"].values()
        if (mine := (det.get("diagnosis") or {}).get(str(r["fault"]["module"]))) and "onset_covered" in mine
    ]
    assert intervals and all(m["onset_earliest"] <= m["onset"] <= m["onset_latest"] for m in intervals)
    # the roles are derived from the alarms a record holds: attributed again, they are what the run gave
    again = copy.deepcopy(records)
    for r in again:
        for det in r["detectors"].values():
            for m in (det.get("diagnosis") or {}).values():
                m.pop("consequential_of", None)
                m.pop("consequential_of_before", None)
    attribute_records(again, {"paper_two_link": [1, 2]})
    assert again == records
    report = write_report(results, tmp_path / "out", "mrr evaluate", figures=False).read_text()
    attribution = report.split("## Attribution with one fault and with two")[1]
    assert "| paper_two_link | paper | two faults | as shipped | 4 |" in attribution
    assert "| paper_two_link | paper | two faults | before | 4 |" in attribution
    assert all(isinstance(m["onset_covered"], bool) and m["onset_width"] >= 0.0 for m in intervals)
    # the figures count the single-fault runs only
    assert all(f["fault_runs"] + f["fault_runs_without_effect"] + f["fault_runs_onset_before_t_c"] == 6
               for f in results["figures"]["paper_two_link"].values())  # fmt: skip


def test_a_study_grown_by_runs_keeps_what_it_did(study_run, tmp_path: Path) -> None:
    """More fault runs and fault-free hours in the same folder: the runs done stay, only the new ones run; any other
    change is another study."""
    import shutil

    study, folder, _, _ = study_run
    out = tmp_path / "out"
    shutil.copytree(folder / "out", out)
    before = (out / "runs.jsonl").read_text().splitlines()
    robots = {k: e.model_copy(update={"fault_runs": e.fault_runs + 2}) for k, e in study.robots.items()}
    grown = study.model_copy(update={"robots": robots, "fault_free_hours": study.fault_free_hours * 2})
    messages: list[str] = []
    results = run_study(grown, out, jobs=1, progress=messages.append)
    assert any("grows by" in m for m in messages) and any("resuming: 8 of" in m for m in messages)
    after = (out / "runs.jsonl").read_text().splitlines()
    assert after[: len(before)] == before and results["runs"]["fault"] == 8
    # 0.012 h of 20 s runs: 3 (ceil(2.16)), where 0.006 h were 2
    assert (results["runs"]["fault_free"], study_run[2]["runs"]["fault_free"]) == (3, 2)
    # a grown draw is still this study's from now on; a changed setting is not
    assert run_study(grown, out, jobs=1)["runs"]["fault"] == 8
    with pytest.raises(StudyError, match="another study"):
        run_study(grown.model_copy(update={"margin": 2.0}), out, jobs=1)
    # nor is a study with fewer runs than the folder's (its records would count runs it does not draw)
    with pytest.raises(StudyError, match="another study"):
        run_study(study, out, jobs=1)
