"""The batch form of the simulation against the per-run form, and what it does on its own."""

from __future__ import annotations

import numpy as np
import pytest

from mrr_contract.config import RobotConfig, default_config_path, load_robot_config
from mrr_contract.errors import ConfigError
from mrr_contract.scenario import (
    ControllerConfig,
    FaultConfig,
    FrictionScale,
    ModuleTruth,
    NoiseConfig,
    PayloadConfig,
    PlantConfig,
    ScenarioConfig,
    TrajectoryConfig,
)
from sim_bus.batch import simulate_batch
from sim_bus.simulate import simulate


def runs(robot_name: str) -> tuple[RobotConfig, list[ScenarioConfig]]:
    path = str(default_config_path(f"robots/{robot_name}.yaml"))
    robot = load_robot_config(path)
    ids = [m.id for m in robot.modules]
    # each run its own seed, noise, motion, truth, payload and fault; the same sub-steps (12) for all
    scenarios = [
        ScenarioConfig(name="plain", robot=path, duration=1.0, seed=1, substeps=12),
        ScenarioConfig(
            name="truth, payload, ramp",
            robot=path,
            duration=1.0,
            seed=2,
            substeps=12,
            noise=NoiseConfig(velocity=2e-3, torque=5e-4, velocity_quantum=1e-3),
            plant=PlantConfig(
                modules={ids[0]: ModuleTruth(rotor_inertia=1.05, friction=FrictionScale(B=0.9, Fc=1.02))},
                payloads=[PayloadConfig(module=ids[-1], mass=0.2, com=[0.05, 0.0, 0.0], at=0.3, until=0.7)],
            ),
            faults=[FaultConfig(module=ids[-1], kind="ramp", onset=0.4, rate=0.5, end=0.8)],
        ),
        ScenarioConfig(
            name="own motion, bias",
            robot=path,
            duration=1.0,
            seed=3,
            substeps=12,
            controller=ControllerConfig(kp=800.0, kd=55.0, feedforward_scale=0.9),
            trajectories={ids[0]: TrajectoryConfig(amplitudes=[0.3], frequencies=[2.0], offset=0.1)},
            faults=[FaultConfig(module=ids[0], kind="bias", onset=0.5, size=0.02)],
        ),
    ]
    return robot, scenarios


@pytest.mark.parametrize("robot_name", ["paper_two_link", "spatial_chain_gravity"])
def test_the_batch_is_each_run_simulated_alone(robot_name: str) -> None:
    # the spatial chain's axes are not parallel: its rotors' geometry changes with q, per run
    robot, scenarios = runs(robot_name)
    batch = simulate_batch(scenarios, robot)
    assert batch.substeps == 12 and not batch.diverged
    for r, sc in enumerate(scenarios):
        one = simulate(sc, robot)
        log = batch.log(r)
        assert log.path == one.log.path
        np.testing.assert_array_equal(log.t, one.log.t)
        np.testing.assert_array_equal(log.module, one.log.module)
        # the same equations over arrays instead of floats: they agree to rounding (sums in another order)
        for name in ("q", "qd", "tau_s", "tau_cmd"):
            scale = float(np.max(np.abs(getattr(one.log, name))))
            np.testing.assert_allclose(getattr(log, name), getattr(one.log, name), rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(batch.applied[:, r], one.applied, rtol=0, atol=1e-10)


def test_a_run_that_diverges_stops_alone() -> None:
    robot, scenarios = runs("paper_two_link")
    # no torque limit, a position gain a thousand times too high and almost no viscous friction: unstable
    robot = robot.model_copy(update={"modules": [m.model_copy(update={"torque_limit": None}) for m in robot.modules]})
    wild = scenarios[0].model_copy(
        update={"name": "wild", "plant": PlantConfig(modules={1: ModuleTruth(friction=FrictionScale(B=1e-6))})}
    )
    wild = wild.model_copy(update={"controller": ControllerConfig(kp=1e6, kd=1.0)})
    batch = simulate_batch([scenarios[0], wild], robot)
    assert list(batch.diverged) == [1] and "diverged at t=" in batch.diverged[1]
    assert np.isfinite(batch.q[:, 0]).all()
    k = np.flatnonzero(~np.isfinite(batch.q[:, 1, 0]))
    assert k.size and np.isnan(batch.q[k[0] :, 1]).all()


def test_a_batch_of_runs_that_do_not_fit_together_is_refused_naming_them() -> None:
    robot, scenarios = runs("paper_two_link")
    longer = scenarios[1].model_copy(update={"duration": 2.0})
    with pytest.raises(ConfigError, match=r"scenarios\.1\.duration"):
        simulate_batch([scenarios[0], longer], robot)
    stranger = scenarios[0].model_copy(update={"faults": [FaultConfig(module=7, kind="bias", onset=0.1, size=0.1)]})
    with pytest.raises(ConfigError, match=r"scenarios\.0\.faults.*module 7"):
        simulate_batch([stranger], robot)


@pytest.mark.parametrize("robot_name", ["paper_two_link", "spatial_chain_gravity"])
def test_a_plant_without_eq_13s_coupling_is_each_run_alone_too_and_differs_from_the_coupled(robot_name: str) -> None:
    robot, scenarios = runs(robot_name)
    uncoupled = [sc.model_copy(update={"plant": sc.plant.model_copy(update={"coupling": False})}) for sc in scenarios]
    batch = simulate_batch(uncoupled, robot)
    coupled = simulate_batch(scenarios, robot)
    for r, sc in enumerate(uncoupled):
        one = simulate(sc, robot)
        scale = float(np.max(np.abs(one.log.tau_s)))
        np.testing.assert_allclose(batch.log(r).tau_s, one.log.tau_s, rtol=0, atol=1e-10 * scale)
    # the coupling moves the outer modules' rotors (module 2 of the two-link arm turns with link 1)
    outer = coupled.log(0).module != robot.modules[0].id
    assert np.max(np.abs(coupled.log(0).tau_s[outer] - batch.log(0).tau_s[outer])) > 1e-6
    mixed = [scenarios[0], uncoupled[1]]
    with pytest.raises(ConfigError, match=r"scenarios\.1\.plant\.coupling"):
        simulate_batch(mixed, robot)
