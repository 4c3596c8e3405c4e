"""Robot and detector configuration: the shipped files, and bad values named with file and field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from mrr_contract.config import (
    DetectorConfig,
    default_config_path,
    load_detector_config,
    load_robot_config,
)
from mrr_contract.errors import ConfigError

FRICTION = {"B": 0.12, "Fc": 0.015, "Fs": 0.0152, "Ftau": 100.0, "g1": 4.9, "g2": 0.6}
MODULE = {"id": 1, "rotor_inertia": 1.68e-5, "gear_ratio": 101, "friction": FRICTION}


def test_shipped_robot_is_table_1() -> None:
    robot = load_robot_config()
    assert robot.name == "paper_two_link"
    j1, j2 = robot.modules
    assert (j1.rotor_inertia, j1.gear_ratio) == (1.68e-5, 101)
    assert j1.friction.theta == (0.12, 0.015, 0.0152, 100.0)
    assert (j1.friction.g1, j1.friction.g2) == (4.9, 0.6)
    assert j2.friction.theta == (0.1, 0.0124, 0.0143, 90.0)
    assert (j2.friction.g1, j2.friction.g2) == (5.2, 0.8)


def test_shipped_detector_settings_are_section_4() -> None:
    robot = load_robot_config()
    for name in ("detectors/paper_settings.yaml", "detectors/paper.yaml"):
        cfg = load_detector_config(default_config_path(name))
        s = cfg.defaults
        assert (s.alpha, s.beta, s.sigma0, s.Gamma) == (1.0, 10.0, 0.1, [3.5, 2.0, 2.25, 3.0])
        assert s.theta_hat0_scale == [1.3, 0.7, 1.3, 0.7]
        assert s.M0 > 100.0  # above |theta| (~100)
    paper = load_detector_config(default_config_path("detectors/paper.yaml"), robot=robot)
    for m in robot.modules:
        s = paper.settings_for(m.id)
        assert s.t_c is not None and s.rho_c is not None
        assert s.initial_estimate(m) == pytest.approx(
            tuple(x * k for x, k in zip(m.friction.theta, (1.3, 0.7, 1.3, 0.7), strict=True))
        )


# Each robot of the study ships the detector that did best on its held-out runs (scripts/ship_detectors.sh);
# the file must serve every module of its robot and carry how it did on the runs it never saw.
SHIPPED = [
    ("robots/paper_two_link.yaml", "detectors/paper_two_link.yaml"),
    ("robots/paper_two_link_plus.yaml", "detectors/paper_two_link_plus.yaml"),
    ("robots/spatial_chain_gravity.yaml", "detectors/spatial_chain_gravity.yaml"),
    ("robots/panda.yaml", "detectors/panda.yaml"),
    ("robots/paper_two_link.yaml", "detectors/paper.yaml"),
]


@pytest.mark.parametrize(("robot_file", "detector_file"), SHIPPED)
def test_shipped_detectors_serve_their_robot(robot_file: str, detector_file: str) -> None:
    robot = load_robot_config(default_config_path(robot_file))
    cfg = load_detector_config(default_config_path(detector_file), robot=robot)  # raises if a module lacks rho_c
    text = default_config_path(detector_file).read_text()
    if cfg.calibration is not None:  # calibrated by the study: its held-out record is in the file and header
        assert set(cfg.calibration.holdout) == {m.id for m in robot.modules}
        assert all(h.runs > 0 for h in cfg.calibration.holdout.values())
        assert "Held out" in text
    else:  # derived (the hot-pluggable chain): says from what
        assert "paper_two_link.yaml" in text.splitlines()[0]


def test_default_detector_is_the_shipped_one_for_the_paper_robot() -> None:
    assert load_detector_config() == load_detector_config(default_config_path("detectors/paper_two_link.yaml"))


def write(tmp_path: Path, data) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


ROBOT_CASES = [
    # (change to the robot file, field named, words of what is allowed)
    ({"modules": [{**MODULE, "rotor_inertia": -1e-5}]}, "modules.0.rotor_inertia", "greater than 0"),
    ({"modules": [{**MODULE, "gear_ratio": "101"}]}, "modules.0.gear_ratio", "valid number"),
    (
        {"modules": [{**MODULE, "friction": {**FRICTION, "B": -0.1}}]},
        "modules.0.friction.B",
        "greater than or equal to 0",
    ),
    ({"modules": [{**MODULE, "colour": "red"}]}, "modules.0.colour", "unknown key"),
    ({"modules": [{**MODULE, "joint_axis": [0, 0, 0]}]}, "modules.0.joint_axis", "non-zero"),
    ({"modules": [MODULE, MODULE]}, "<top level>", "unique"),
    ({"modules": []}, "modules", "at least 1"),
    ({"name": "two link!"}, "name", "pattern"),
    (
        {"modules": [{**MODULE, "friction": {**FRICTION, "g1": float("nan")}}]},
        "modules.0.friction.g1",
        "finite",
    ),
]


@pytest.mark.parametrize(("change", "field", "allowed"), ROBOT_CASES)
def test_bad_robot_value_names_file_field_and_allowed(tmp_path, change, field, allowed) -> None:
    data = {"name": "r", "modules": [MODULE], **change}
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    text = str(info.value)
    assert str(path) in text and field in text and allowed in text, text


DETECTOR_CASES = [
    ({"defaults": {"Gamma": [3.5, 2.0, -2.25, 3.0]}}, "defaults.Gamma", "positive"),
    (
        {"defaults": {"Gamma": [[1, 2, 0, 0], [2, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
        "defaults.Gamma",
        "positive definite",
    ),
    (
        {"defaults": {"Gamma": [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}},
        "defaults.Gamma",
        "symmetric",
    ),
    ({"defaults": {"beta": 0}}, "defaults.beta", "greater than 0"),
    ({"defaults": {"alpha": "1.0"}}, "defaults.alpha", "valid number"),
    ({"defaults": {"threshold": "adaptive"}}, "defaults.threshold", "'dead_zone' or 'fixed'"),
    ({"defaults": {"theta_hat0": [1, 2, 3]}}, "defaults.theta_hat0", "at least 4"),
    ({"defaults": {"theta_hat0": [1, 2, 3, 4], "theta_hat0_scale": [1, 1, 1, 1]}}, "defaults", "not both"),
    ({"modules": {1: {"rho_c": -0.01}}}, "modules.1.rho_c", "greater than 0"),
    ({"modules": {2: {"sigma": 0.1}}}, "modules.2.sigma", "unknown key"),
    ({"defaults": {"epsilon": 1e-3}, "extra": 1}, "extra", "unknown key"),
]


@pytest.mark.parametrize(("data", "field", "allowed"), DETECTOR_CASES)
def test_bad_detector_value_names_file_field_and_allowed(tmp_path, data, field, allowed) -> None:
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as info:
        load_detector_config(path)
    text = str(info.value)
    assert str(path) in text and field in text and allowed in text, text


def test_detector_checked_against_the_robot(tmp_path) -> None:
    robot = load_robot_config()
    path = write(tmp_path, {"defaults": {"M0": 50.0, "t_c": 1.0}, "modules": {1: {"rho_c": 0.01}}})
    with pytest.raises(ConfigError) as info:
        load_detector_config(path, robot=robot)
    text = str(info.value)
    assert "defaults.M0" in text and "must be above |theta|" in text  # eq (34): M0 > |theta|
    assert "modules.2.rho_c" in text and "mrr calibrate" in text  # module 2 has no threshold


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("defaults: [1, 2", "not valid YAML: line 1"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("defaults:\n  beta: 1e-3\n", None),
    ],
)
def test_yaml_problems(tmp_path, text, message) -> None:
    path = write(tmp_path, text)
    if message is None:
        # YAML 1.1 would read 1e-3 as a string; the loader reads it as the float users mean
        assert load_detector_config(path).defaults.beta == 1e-3
        return
    with pytest.raises(ConfigError, match=message):
        load_detector_config(path)


def test_missing_file_is_named(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_robot_config(tmp_path / "nope.yaml")


def test_overrides_replace_the_initial_estimate_kind() -> None:
    cfg = DetectorConfig.model_validate(
        {
            "defaults": {"theta_hat0_scale": [1.3, 0.7, 1.3, 0.7]},
            "modules": {1: {"theta_hat0": [0.1, 0.01, 0.01, 50.0]}},
        }
    )
    assert cfg.settings_for(1).theta_hat0 == [0.1, 0.01, 0.01, 50.0]
    assert cfg.settings_for(2).theta_hat0_scale == [1.3, 0.7, 1.3, 0.7]
