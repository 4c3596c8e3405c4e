"""Commissioning an instance: the robot file its detectors get is identified from the instance's own runs."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.commissioning import commission
from experiments.draw import RunSpec, excitation_motion
from mrr_contract.config import RobotConfig, load_robot_config
from mrr_contract.errors import StudyError
from mrr_contract.scenario import FrictionScale, ModuleTruth, NoiseConfig, PlantConfig
from mrr_contract.study import CommissioningDraw

ROBOT = "configs/robots/paper_two_link.yaml"

# a short run keeps the test fast: one 20 s period (the study's default runs 120 s)
SHORT = CommissioningDraw(duration=20.0)


def pair(robot: RobotConfig, key: str, instance: int, plant: PlantConfig, seed: int, how: CommissioningDraw = SHORT):
    motion = excitation_motion(robot, how)

    def run(role: str, s: int) -> RunSpec:
        return RunSpec(
            id=f"{key}#{instance}/{role}",
            robot=key,
            role=role,
            duration=how.duration,
            seed=s,
            noise=NoiseConfig(),
            trajectories=motion,
            plant=plant,
            instance=instance,
        )

    return run("excitation", seed), run("validation", seed + 1)


def test_the_excitation_is_each_modules_fourier_series_within_its_limits() -> None:
    robot = load_robot_config(ROBOT)
    motion = excitation_motion(robot, SHORT)
    assert sorted(motion) == [m.id for m in robot.modules]
    t = np.linspace(0.0, SHORT.period, 20001)
    n = len(robot.modules)
    for k, traj in enumerate(motion.values()):
        # a 20 s base period, 5 harmonics per joint, each joint its own (joint k of n: k + 1, k + 1 + n, ...) [rad/s]
        w = np.asarray(traj.frequencies)
        assert w == pytest.approx(2 * np.pi / SHORT.period * (k + 1 + n * np.arange(5)))
        A, phi = np.asarray(traj.amplitudes)[:, None], np.asarray(traj.phases)[:, None]
        qd = (A * w[:, None] * np.cos(w[:, None] * t + phi)).sum(axis=0)
        qdd = (-A * w[:, None] ** 2 * np.sin(w[:, None] * t + phi)).sum(axis=0)
        # within the limits (0.1 %: the grid's and the optimizer's tolerance), and using them: a series that
        # barely moved would excite nothing
        assert np.abs(qd).max() <= SHORT.max_velocity * 1.001
        assert np.abs(qdd).max() <= SHORT.max_acceleration * 1.001
        assert np.abs(qd).max() > 0.5 * SHORT.max_velocity or np.abs(qdd).max() > 0.5 * SHORT.max_acceleration


@pytest.mark.slow
def test_each_instance_gets_the_robot_file_identified_from_its_own_runs() -> None:
    """Two instances of the two-link arm, one with its viscous friction 15 % over the file's and one 15 % under:
    each gets its own B back, not the file's. Tolerance 1 %: seen within 0.02 % (B, Fc, Fs; 20 s and 40 s runs; the
    in-class plant), and the file's value is 15 % away, so the test tells the two apart."""
    robot = load_robot_config(ROBOT)
    ids = [m.id for m in robot.modules]

    def plant(factor: float) -> PlantConfig:
        return PlantConfig(modules={i: ModuleTruth(friction=FrictionScale(B=factor)) for i in ids})

    seen: list[str] = []
    runs = [pair(robot, "arm", 0, plant(1.15), 10), pair(robot, "arm", 1, plant(0.85), 20)]
    out = commission(robot, runs, SHORT, progress=seen.append)
    assert sorted(out) == ["arm#0", "arm#1"]
    assert any("2 instance(s)" in line for line in seen)
    for name, factor in (("arm#0", 1.15), ("arm#1", 0.85)):
        got = out[name]
        for m in robot.modules:
            found = next(x for x in got.robot.modules if x.id == m.id)
            assert found.friction.B == pytest.approx(m.friction.B * factor, rel=0.01), (name, m.id)
            assert found.friction.Fc == pytest.approx(m.friction.Fc, rel=0.01), (name, m.id)
            assert found.friction.Fs == pytest.approx(m.friction.Fs, rel=0.01), (name, m.id)
            record = found.identification
            assert record is not None
            assert record.sources[0].startswith(f"{name}/excitation")
            assert record.validation_sources == [f"{name}/validation"]
            assert record.validation is not None and record.validation.samples > 0
            assert record.std_error["B"] > 0.0
            assert got.results[m.id].validation is not None


def test_a_diverging_instance_is_named() -> None:
    robot = load_robot_config(ROBOT)
    # a rotor a thousand times lighter than the controller's model: its loop is unstable at 1 kHz
    ids = [m.id for m in robot.modules]
    plant = PlantConfig(modules={i: ModuleTruth(rotor_inertia=1e-3) for i in ids})
    how = CommissioningDraw(duration=2.0, substeps=1)
    with pytest.raises(StudyError, match="light#0/excitation"):
        commission(robot, [pair(robot, "light", 0, plant, 0, how)], how)
