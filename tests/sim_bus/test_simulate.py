"""Closed-loop runs: the motor-side model on the simulated signals, faults, sensors, other chains."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from module_agent.core import friction_torque
from module_agent.offline import calibrate_logs, detect_log
from mrr_contract.config import default_config_path, load_detector_config, load_robot_config
from mrr_contract.scenario import FaultConfig, NoiseConfig, ScenarioConfig, load_scenario
from sim_bus.simulate import simulate

QUIET = NoiseConfig(velocity=0.0, torque=0.0)


@pytest.fixture(scope="module")
def noise_free_run():
    return simulate(ScenarioConfig(duration=3.0, noise=QUIET))


def test_motor_side_eq_1_2_hold_on_the_simulated_signals(noise_free_run) -> None:
    # I_m gamma thdd + F(thd, tau_s) + delta + tau_s/gamma = u with thdd from finite differences of the
    # logged velocity over each 1 ms sample (the torques are held, the other terms vary little inside it).
    # The residual is O(h) of the terms' variation: measured below 2 % of the RMS command; tolerance 5 %.
    r = noise_free_run
    robot = load_robot_config()
    h = r.t[1] - r.t[0]
    for i, m in enumerate(robot.modules):
        thdd = np.diff(r.thd[:, i]) / h
        F = friction_torque(r.thd[:-1, i], r.tau_s[:-1, i], m.friction.theta, m.friction.g1, m.friction.g2)
        delta = m.rotor_inertia * np.diff(r.qd_link[:, 0]) / h if i == 1 else 0.0  # eq (13), parallel axes
        lhs = m.rotor_inertia * m.gear_ratio * thdd + F + delta + r.tau_s[:-1, i] / m.gear_ratio
        resid = lhs - r.applied[:-1, i]
        rms = np.sqrt(np.mean(r.command[:, i] ** 2))
        assert np.sqrt(np.mean(resid**2)) < 0.05 * rms


def test_logged_samples_are_the_module_measurements(noise_free_run) -> None:
    r = noise_free_run
    log = r.log
    assert list(np.unique(log.module)) == [1, 2]
    np.testing.assert_array_equal(log.qd[log.module == 1], r.thd[:, 0])  # noise-free: motor encoder velocity
    np.testing.assert_array_equal(log.tau_cmd[log.module == 2], r.command[:, 1])
    np.testing.assert_allclose(log.tau_s[log.module == 1], r.tau_s[:, 0])
    # the controller tracks: within a milliradian of the desired motion
    assert np.max(np.abs(r.th - r.q_des)) < 1e-3


@pytest.mark.parametrize(
    ("fault", "check"),
    [
        (FaultConfig(module=1, kind="free_swing", onset=1.0, end=2.0), "zero"),
        (FaultConfig(module=2, kind="ramp", onset=1.0, rate=0.5), "ramp"),
        (FaultConfig(module=1, kind="saturation", onset=1.0, level=0.05), "clip"),
    ],
)
def test_each_fault_changes_the_applied_torque_as_specified(fault: FaultConfig, check: str) -> None:
    r = simulate(ScenarioConfig(duration=2.5, faults=[fault], noise=QUIET))
    i = fault.module - 1
    other = 1 - i
    on = (r.t >= fault.onset) & ((r.t < fault.end) if fault.end else True)
    np.testing.assert_array_equal(r.applied[~on, i], r.command[~on, i])  # before (and after) the fault
    np.testing.assert_array_equal(r.applied[:, other], r.command[:, other])  # the other module untouched
    if check == "zero":
        assert np.all(r.applied[on, i] == 0.0)
    elif check == "ramp":
        np.testing.assert_allclose(
            r.command[on, i] - r.applied[on, i], fault.rate * (r.t[on] - fault.onset), atol=1e-12
        )
    else:
        np.testing.assert_array_equal(r.applied[on, i], np.clip(r.command[on, i], -fault.level, fault.level))
        assert np.any(np.abs(r.command[on, i]) > fault.level)  # the level is below what the motion needs


def test_sensor_noise_is_seeded_and_quantization_applies() -> None:
    sc = ScenarioConfig(duration=0.2, noise=NoiseConfig(velocity=1e-3, torque=1e-3, torque_quantum=1e-3))
    a, b = simulate(sc), simulate(sc)
    c = simulate(sc.model_copy(update={"seed": 1}))
    np.testing.assert_array_equal(a.log.qd, b.log.qd)
    assert not np.array_equal(a.log.qd, c.log.qd)
    q = a.log.tau_s / 1e-3
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)


def test_three_module_chain_with_non_parallel_axes_stays_quiet() -> None:
    # calibrate on one fault-free run, monitor another (other noise seed): no flag on any module
    sc = load_scenario(default_config_path("scenarios/three_module_fault_free.yaml"))
    robot = load_robot_config(sc.robot)
    assert [m.unit_axis for m in robot.modules] == [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]
    base = load_detector_config(default_config_path("detectors/paper_settings.yaml"))
    train = simulate(sc.model_copy(update={"duration": 40.0, "seed": 5}))
    cfg = calibrate_logs([train.log], robot, base, initial_scales=[(1.3, 0.7, 1.3, 0.7), (0.7, 1.3, 0.7, 1.3)])
    _, summaries = detect_log(simulate(sc.model_copy(update={"seed": 6})).log, robot, cfg)
    assert [s.module for s in summaries] == [1, 2, 3]
    assert all(s.first_fault_time is None for s in summaries), summaries


def test_plant_stays_out_of_the_agent_and_supervisor_imports() -> None:
    code = (
        "import sys, json; import module_agent, module_agent.offline, module_agent.replay, supervisor, mrr_cli.main; "
        "print(json.dumps([m for m in ('pinocchio', 'matplotlib') if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []
