"""The batch form of the simulation against the per-run form, and what it does on its own."""

from __future__ import annotations

import numpy as np
import pytest

from mrr_contract.config import RobotConfig, default_config_path, load_robot_config
from mrr_contract.errors import ConfigError
from mrr_contract.realism import RealismConfig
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
from sim_bus.batch import engine, simulate_batch
from sim_bus.chain import build_chain, link_arrays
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


# ---------------------------------------------------------------- the compiled sub-steps (numba) against numpy's
ROBOTS = ["paper_two_link", "spatial_chain_gravity", "panda"]


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_the_compiled_articulated_body_algorithm_is_pinocchios(robot_name: str) -> None:
    pytest.importorskip("numba")
    import pinocchio as pin

    from sim_bus import _plant_kernels as kernels

    robot = load_robot_config(str(default_config_path(f"robots/{robot_name}.yaml")))
    p = build_chain(robot)
    links = link_arrays(p)
    assert links is not None
    work = kernels.aba_workspace(p.n)
    rng = np.random.default_rng(11)
    for _ in range(50):
        q, qd, tau = rng.normal(0.0, 2.0, p.n), rng.normal(0.0, 3.0, p.n), rng.normal(0.0, 5.0, p.n)
        want = np.asarray(pin.aba(p.model, p.data, q, qd, tau))
        got = np.empty(p.n)
        kernels.aba(
            q,
            qd,
            tau,
            links.R_place,
            links.p_place,
            links.axis,
            links.inertia,
            links.armature,
            links.gravity,
            got,
            work,
        )
        # the same algorithm, sums in another order: rounding of the largest acceleration
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(want)))))
        # and the axes eq (13)'s geometry is made of: the angular rows of pinocchio's joint Jacobian
        Z = np.asarray(pin.computeJointJacobians(p.model, p.data, q)).reshape(6, -1)[3:6].T
        axes = np.empty((p.n, 3))
        kernels._axes(q, links.R_place, links.axis, axes)
        np.testing.assert_allclose(axes, Z, rtol=0, atol=1e-14)


def realism_runs(robot_name: str) -> tuple[RobotConfig, list[ScenarioConfig]]:
    """Three runs of their own, two of them outside the model's class (LuGre, warm-up, ripple, torque constant,
    sensor and encoder), with a payload and faults: every branch of the sub-step loop."""
    robot, scenarios = runs(robot_name)
    ids = [m.id for m in robot.modules]
    every = RealismConfig.model_validate(
        {
            "friction": {"model": "lugre", "presliding": 5e-4, "stribeck_shape": 1.2},
            "thermal": {"start": -20.0, "warm_up": 0.5},
            "ripple": {"wave_generator": 0.1, "output": 0.05},
            "actuator": {"torque_constant": 0.95},
            "torque_sensor": {"gain": 1.01, "offset": 0.002},
            "encoder": {"counts": 16384},
        }
    )
    lugre_on_one = RealismConfig.model_validate({"friction": {"model": "lugre", "presliding": 2e-4}})
    out = [
        scenarios[0].model_copy(update={"plant": PlantConfig(realism=every)}),
        scenarios[1].model_copy(
            update={
                "plant": scenarios[1].plant.model_copy(update={"modules": {ids[0]: ModuleTruth(realism=lugre_on_one)}})
            }
        ),
        scenarios[2],
    ]
    return robot, out


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_the_compiled_sub_steps_are_numpys(robot_name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("numba")
    robot, scenarios = realism_runs(robot_name)
    monkeypatch.setenv("MRR_ENGINE", "python")
    assert engine() == "python"
    slow = simulate_batch(scenarios, robot)
    monkeypatch.delenv("MRR_ENGINE")
    assert engine() == "compiled"
    fast = simulate_batch(scenarios, robot)
    assert (slow.engine, fast.engine) == ("python", "compiled") and not slow.diverged and not fast.diverged
    for name in ("q", "qd", "tau_s", "tau_cmd", "applied"):
        want, got = getattr(slow, name), getattr(fast, name)
        # the same equations, sums in another order: rounding, grown by the stiff sensor springs over 1000 samples
        # (measured up to 2e-10 of the largest value on the Panda; an error in any term is of the order of 1)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-8 * float(np.max(np.abs(want))), err_msg=name)
