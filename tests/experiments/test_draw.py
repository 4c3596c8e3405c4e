"""The study's draw: reproducible from its seed, the report's runs apart from the calibration's, motions in bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.draw import RunSpec, draw_motion, draw_study, scenario_of, unit_of
from mrr_contract.config import default_config_path
from mrr_contract.errors import ConfigError
from mrr_contract.scenario import ModuleTruth
from mrr_contract.study import QUICK_SHARE, CommissioningDraw, MotionDraw, load_study_config, quick_study

STUDY = load_study_config()


def test_the_same_seed_gives_the_same_draw_and_another_seed_another() -> None:
    a, b = draw_study(STUDY), draw_study(STUDY)
    assert a == b
    c = draw_study(STUDY.model_copy(update={"seed": STUDY.seed + 1}))
    assert [s.seed for s in a] != [s.seed for s in c]


def test_the_draw_has_the_studys_runs_and_keeps_the_report_apart_from_the_calibration() -> None:
    specs = draw_study(STUDY)
    for key, entry in STUDY.robots.items():
        mine = [s for s in specs if s.robot == key]
        counts = {role: sum(1 for s in mine if s.role == role) for role in ("calibration", "fault_free", "fault")}
        assert counts == {
            "calibration": STUDY.calibration_runs,
            "fault_free": math.ceil(STUDY.fault_free_hours * 3600 / STUDY.fault_free_duration),
            "fault": entry.fault_runs,
        }
        calibration = [s for s in mine if s.role == "calibration"]
        report = [s for s in mine if s.role != "calibration"]
        seen = {(s.seed, str(s.trajectories), str(s.plant)) for s in calibration}
        assert not any((s.seed, str(s.trajectories), str(s.plant)) in seen for s in report)
        assert all(s.fault is not None for s in mine if s.role == "fault")
        assert all(s.fault is None for s in mine if s.role != "fault")
    assert len({s.seed for s in specs}) == len(specs)
    assert len({s.id for s in specs}) == len(specs)


def test_faults_cover_every_kind_module_and_the_onset_range() -> None:
    faults = [s.fault for s in draw_study(STUDY) if s.fault is not None]
    assert {f.kind for f in faults} == set(STUDY.faults.sizes)
    lo, hi = STUDY.faults.onset.low, STUDY.faults.onset.high
    assert all(lo <= f.onset <= hi for f in faults)
    assert all(f.end is None or f.onset < f.end < STUDY.fault_duration for f in faults)
    ending = sum(f.end is not None for f in faults) / len(faults)
    assert 0.2 < ending < 0.4  # the study's 0.3 (binomial over ~450 faults: +-0.07 at 3 sigma)
    bias = [f.size for f in faults if f.kind == "bias"]
    assert min(bias) < 0 < max(bias)  # the sign is drawn


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lo=st.floats(-3.0, 0.0), width=st.floats(0.1, 4.0))
def test_a_drawn_motion_stays_in_its_joint_range_and_speed_bounds(seed: int, lo: float, width: float) -> None:
    draw = MotionDraw(max_velocity=1.5, max_acceleration=8.0)
    tr = draw_motion(np.random.default_rng(seed), draw, [lo, lo + width])
    amp, w = np.array(tr.amplitudes), np.array(tr.frequencies)
    # the bounds hold for any phases: sums of the components' peaks
    assert tr.offset - amp.sum() >= lo - 1e-9 and tr.offset + amp.sum() <= lo + width + 1e-9
    assert (amp * w).sum() <= draw.max_velocity * (1 + 1e-9)
    assert (amp * w * w).sum() <= draw.max_acceleration * (1 + 1e-9)
    assert draw.frequency.low * (1 - 1e-9) <= w.min() and w.max() <= draw.frequency.high * (1 + 1e-9)


def test_a_scenario_takes_the_faults_size_relative_to_tau_ref() -> None:
    spec = next(s for s in draw_study(STUDY) if s.fault is not None and s.fault.kind == "bias")
    assert spec.fault is not None
    sc = scenario_of(spec, STUDY, {spec.fault.module: 0.2, 99: 1.0})
    assert sc.faults[0].size == pytest.approx(0.2 * spec.fault.size)
    assert sc.seed == spec.seed and sc.duration == STUDY.fault_duration and sc.plant == spec.plant
    ramp = spec.model_copy(update={"fault": spec.fault.model_copy(update={"kind": "ramp", "size": 0.3})})
    assert scenario_of(ramp, STUDY, {spec.fault.module: 0.2}).faults[0].rate == pytest.approx(0.06)


def test_the_draw_round_trips_through_json() -> None:
    spec = draw_study(STUDY)[-1]
    assert RunSpec.model_validate_json(spec.model_dump_json()) == spec


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("seed: -1", "seed"),
        ("margins: [0.5, 2.0]", "margins must include 1.0"),
        ("faults: {sizes: {gain_loss: [1.5]}, onset: {low: 1, high: 2}}", "gain_loss gains"),
        ("faults: {sizes: {bias: [0.1]}, onset: {low: 3, high: 1}}", "high 1.0 is below low 3.0"),
        ("fault_duration: 10.0", "not before fault_duration"),
        ("bogus: 1", "bogus"),
        ("robots: {a: {robot: robots/paper_two_link.yaml, commissioning: {}}}", "set instances too"),
        ("robots: {a: {robot: robots/paper_two_link.yaml, instances: 0}}", "instances"),
    ],
)
def test_a_bad_study_file_names_the_field(tmp_path, text: str, field: str) -> None:
    base = (STUDY.model_dump(mode="json")) | {}
    import yaml

    data = yaml.safe_load(text)
    for k, v in data.items():
        base[k] = v
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError, match=field) as info:
        load_study_config(path)
    assert str(path) in str(info.value)


REALISM = {
    "friction": {
        "model": "lugre",
        "presliding": {"low": 1e-4, "high": 1e-3},
        "stribeck_shape": {"low": 0.5, "high": 2.0},
    },
    "thermal": {"start": {"low": -25.0, "high": 0.0}, "warm_up": 300.0, "coulomb": 0.002},
    "actuator": {"torque_constant": {"low": 0.9, "high": 1.1}},
}


def test_a_realism_draw_gives_each_module_its_own_truth_and_leaves_the_rest_as_it_was() -> None:
    """A robot's realism: each field drawn in its range per module and run, from a stream of its own."""
    paper = STUDY.robots["paper_two_link"].model_copy(update={"realism": REALISM})
    study = STUDY.model_copy(update={"robots": {"paper_two_link": paper}})
    plain = STUDY.model_copy(update={"robots": {"paper_two_link": STUDY.robots["paper_two_link"]}})
    real, base = draw_study(study), draw_study(plain)
    assert len(real) == len(base)
    drawn = []
    for r, b in zip(real, base, strict=True):
        # everything else as the study without realism draws it; the figures name it, not "in class"
        assert (r.seed, r.trajectories, r.fault) == (b.seed, b.trajectories, b.fault)
        assert (r.condition, b.condition) == ("realism", None)
        for mid, truth in r.plant.modules.items():
            assert truth.model_copy(update={"realism": None}) == b.plant.modules[mid]
            re = truth.realism
            assert re is not None and re.friction is not None and re.thermal is not None and re.actuator is not None
            assert re.friction.model == "lugre" and 1e-4 <= re.friction.presliding <= 1e-3
            assert -25.0 <= re.thermal.start <= 0.0 and re.thermal.warm_up == 300.0
            drawn.append(re.actuator.torque_constant)
    assert 0.9 <= min(drawn) < max(drawn) <= 1.1 and len(set(drawn)) == len(drawn)
    scenario = scenario_of(real[0], study, {1: 0.1, 2: 0.1})
    assert scenario.plant.realism_of(1).friction is not None


@pytest.mark.parametrize(
    ("realism", "field"),
    [
        ({"friction": {"model": "maxwell"}}, "friction"),
        ({"thermal": {"start": {"low": 0.0}}}, "a range is"),
        ({"thermal": {"start": {"low": 1.0, "high": -1.0}}}, "below low"),
        ({"actuator": {"torque_constant": {"low": 0.9, "high": 3.0}}}, "torque_constant"),
    ],
)
def test_a_bad_realism_draw_is_refused(realism: dict[str, object], field: str) -> None:
    paper = STUDY.robots["paper_two_link"].model_dump()
    with pytest.raises(ValueError, match=field):
        type(STUDY.robots["paper_two_link"]).model_validate(paper | {"realism": realism})


def with_instances(count: int, commissioning: CommissioningDraw | None = None):
    robots = dict(STUDY.robots)
    robots["paper_two_link"] = robots["paper_two_link"].model_copy(
        update={"instances": count, "commissioning": commissioning}
    )
    return STUDY.model_copy(update={"robots": robots})


def test_instances_share_their_truth_and_each_calibrates_on_runs_of_its_own() -> None:
    study = with_instances(3)
    specs = draw_study(study)
    mine = [s for s in specs if s.robot == "paper_two_link"]
    assert {s.instance for s in mine} == {0, 1, 2}
    truths: dict[int | None, dict[int, ModuleTruth]] = {}
    for s in mine:
        # one truth per instance, the same in every run of it (payloads stay each run's own)
        assert truths.setdefault(s.instance, s.plant.modules) == s.plant.modules
    assert len({str(t) for t in truths.values()}) == 3
    cal = [s for s in mine if s.role == "calibration"]
    assert len(cal) == 3 * STUDY.calibration_runs
    assert {unit_of(s) for s in cal} == {"paper_two_link#0", "paper_two_link#1", "paper_two_link#2"}
    assert all(sum(unit_of(s) == u for s in cal) == STUDY.calibration_runs for u in {unit_of(s) for s in cal})
    # the report's runs dealt round: as many as without instances, a third each
    report = [s for s in mine if s.role in ("fault_free", "fault")]
    assert len(report) == sum(1 for s in draw_study(STUDY) if s.robot == "paper_two_link" and s.role != "calibration")
    shares = [sum(s.instance == k for s in report) for k in range(3)]
    assert max(shares) - min(shares) <= 2  # fault-free and fault runs each dealt round: at most 1 apart each
    assert not any(s.role in ("excitation", "validation") for s in specs)
    assert len({s.seed for s in specs}) == len(specs)
    # the other robots draw as before: each robot's streams are its own
    before = [s for s in draw_study(STUDY) if s.robot != "paper_two_link"]
    assert [s for s in specs if s.robot != "paper_two_link"] == before
    assert all(s.instance is None and unit_of(s) == s.robot for s in before)


def test_each_commissioned_instance_gets_an_excitation_and_a_validation_run() -> None:
    how = CommissioningDraw(duration=30.0, harmonics=2)
    specs = draw_study(with_instances(2, how))
    runs = {s.id: s for s in specs if s.role in ("excitation", "validation")}
    assert sorted(runs) == [
        "paper_two_link#0/excitation",
        "paper_two_link#0/validation",
        "paper_two_link#1/excitation",
        "paper_two_link#1/validation",
    ]
    truth = {s.instance: s.plant.modules for s in specs if s.role == "calibration"}
    for k in (0, 1):
        a, b = runs[f"paper_two_link#{k}/excitation"], runs[f"paper_two_link#{k}/validation"]
        # the same excitation on the instance's own truth, unloaded, with noise of its own
        assert a.trajectories == b.trajectories and a.seed != b.seed
        assert a.plant.modules == b.plant.modules == truth[k] and not a.plant.payloads
        assert a.duration == how.duration and len(a.trajectories[1].frequencies) == how.harmonics
    assert len({s.seed for s in specs}) == len(specs)


def with_conditions(instances: int | None):
    robots = {
        "paper_two_link": STUDY.robots["paper_two_link"].model_copy(
            update={"conditions": {"in class": {}, "lugre": {"friction": REALISM["friction"]}}, "instances": instances}
        )
    }
    return STUDY.model_copy(update={"robots": robots})


def test_conditions_deal_the_runs_round_each_with_its_own_truth() -> None:
    specs = draw_study(with_conditions(None))
    assert {s.condition for s in specs} == {"in class", "lugre"}
    for role in ("calibration", "fault_free", "fault"):
        mine = [s for s in specs if s.role == role]
        assert [s.condition for s in mine] == [("in class", "lugre")[k % 2] for k in range(len(mine))]
    for s in specs:
        realism = [t.realism for t in s.plant.modules.values()]
        if s.condition == "in class":
            assert realism == [None, None]  # {}: eq (4)-(6), no truth model over it
        else:
            assert all(r is not None and r.friction is not None and r.friction.model == "lugre" for r in realism)


def test_with_instances_each_condition_gets_its_own() -> None:
    specs = draw_study(with_conditions(2))
    # 2 instances of each condition: instance k has condition k mod 2
    by_instance = {s.instance: s.condition for s in specs}
    assert by_instance == {0: "in class", 1: "lugre", 2: "in class", 3: "lugre"}
    assert sum(s.role == "calibration" for s in specs) == 4 * STUDY.calibration_runs


def test_realism_and_conditions_are_not_both_given() -> None:
    entry = STUDY.robots["paper_two_link"].model_dump() | {"realism": REALISM, "conditions": {"a": {}}}
    with pytest.raises(ValueError, match="not both"):
        type(STUDY.robots["paper_two_link"]).model_validate(entry)
    bad = STUDY.robots["paper_two_link"].model_dump() | {"conditions": {"odd": {"friction": {"model": "maxwell"}}}}
    with pytest.raises(ValueError, match="condition 'odd'"):
        type(STUDY.robots["paper_two_link"]).model_validate(bad)
    for name in ("", "all conditions"):  # the pooled cell's name, or none
        entry = STUDY.robots["paper_two_link"].model_dump() | {"conditions": {name: {}}}
        with pytest.raises(ValueError, match="condition's name"):
            type(STUDY.robots["paper_two_link"]).model_validate(entry)


def test_the_quick_draw_is_the_same_study_smaller() -> None:
    outside = load_study_config(default_config_path("studies/outside.yaml"))
    quick = quick_study(outside)
    assert quick.name == "outside-quick" and quick.seed == outside.seed and quick.candidates == outside.candidates
    assert quick.fault_free_hours == pytest.approx(outside.fault_free_hours * QUICK_SHARE)
    assert quick.calibration_duration == 60.0 < outside.calibration_duration
    for key, entry in outside.robots.items():
        small = quick.robots[key]
        # every condition keeps an instance and a fault run; the excitation is shorter, its design the same
        assert small.conditions == entry.conditions and small.instances == 1
        assert small.fault_runs == max(5, math.ceil(entry.fault_runs * QUICK_SHARE))
        assert small.commissioning is not None and entry.commissioning is not None
        assert small.commissioning.duration == 60.0 and small.commissioning.harmonics == entry.commissioning.harmonics
    # a study without instances or commissioning keeps them unset; its short calibration runs stay as they are
    plain = quick_study(STUDY)
    assert all(e.instances is None and e.commissioning is None for e in plain.robots.values())
    assert plain.calibration_duration == min(STUDY.calibration_duration, 60.0)


def test_two_fault_runs_have_a_second_fault_on_another_module_soon_after_and_change_nothing_else() -> None:
    robots = {k: e.model_copy(update={"two_fault_runs": 40}) for k, e in STUDY.robots.items()}
    study = STUDY.model_copy(update={"robots": robots})
    specs = draw_study(study)
    two = [s for s in specs if s.role == "two_faults"]
    assert len(two) == 40 * len(robots)
    gap = study.faults.second_after
    kinds = set()
    for s in two:
        assert s.fault is not None and s.second is not None and s.duration == study.fault_duration
        assert s.second.module != s.fault.module
        assert gap.low <= s.second.onset - s.fault.onset <= gap.high
        assert s.second.end is None or s.second.onset < s.second.end < study.fault_duration
        sc = scenario_of(s, study, {m: 1.0 for m in range(1, 8)})
        assert [f.module for f in sc.faults] == [s.fault.module, s.second.module]
        kinds.add(s.second.kind)
    # every kind comes second too, and some second faults end (intermittent ones among them)
    assert kinds == set(study.faults.sizes) and any(s.second.end is not None for s in two if s.second)
    # drawn from streams of their own: every other run is as the study without them draws it
    assert [s for s in specs if s.role != "two_faults"] == draw_study(STUDY)
    assert len({s.seed for s in specs}) == len(specs)


def test_a_second_onset_past_the_run_is_refused() -> None:
    robots = {k: e.model_copy(update={"two_fault_runs": 1}) for k, e in STUDY.robots.items()}
    data = STUDY.model_copy(update={"robots": robots}).model_dump()
    data["faults"]["second_after"] = {"low": 0.0, "high": STUDY.fault_duration}
    with pytest.raises(ValueError, match="second onset"):
        type(STUDY).model_validate(data)
