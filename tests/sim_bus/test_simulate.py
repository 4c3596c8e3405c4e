"""Closed-loop runs: the motor-side model on the simulated signals, faults, sensors, other chains."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from module_agent.offline import calibrate_logs, detect_log
from mrr_contract.config import default_config_path, load_detector_config, load_robot_config
from mrr_contract.friction import friction_torque
from mrr_contract.scenario import FaultConfig, NoiseConfig, ScenarioConfig, load_scenario
from sim_bus.batch import simulate_batch
from sim_bus.simulate import simulate

QUIET = NoiseConfig(velocity=0.0, torque=0.0)


@pytest.fixture(scope="module")
def noise_free_run():
    return simulate(ScenarioConfig(duration=3.0, noise=QUIET))


def test_motor_side_eq_1_2_hold_on_the_simulated_signals(noise_free_run) -> None:
    # I_m gamma thdd + F(thd, tau_s) + delta + tau_s/gamma = u with thdd from finite differences of the
    # logged velocity over each 1 ms sample (the torques are held, the other terms vary little inside it).
    # The residual is O(h) of the terms' variation: measured 2.3 % of the RMS command; tolerance 5 %.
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


@pytest.mark.parametrize("scenario_file", [None, "scenarios/three_module_fault_free.yaml"])
def test_motor_side_eq_1_to_3_hold_exactly_at_the_samples(scenario_file) -> None:
    # at each sample instant, with the recorded accelerations: I_m gamma thdd + F + delta + tau_s/gamma = u,
    # F at the velocity the plant's friction acted at (within h/2 thdd of thd: checked below),
    # delta of eq (13) recomputed here from the axes and the link accelerations (velocity terms included
    # on the three-module chain). Exact up to rounding: 1e-12 relative to the command's scale.
    from sim_bus.chain import build_chain, coupling_terms

    sc = ScenarioConfig(duration=0.5, noise=QUIET)
    if scenario_file is not None:
        sc = load_scenario(default_config_path(scenario_file)).model_copy(update={"duration": 0.5, "noise": QUIET})
    robot = load_robot_config(sc.robot)
    r = simulate(sc, robot)
    p = build_chain(robot)
    scale = np.max(np.abs(r.applied))
    for k in range(0, r.t.size, 25):
        C, dv = coupling_terms(r.q_link[k].tolist(), r.qd_link[k].tolist(), p)
        for i, m in enumerate(robot.modules):
            # the friction acts at the first sub-step's predicted midpoint velocity (chain.midpoint_velocities)
            v = r.thd_friction[k, i]
            F = friction_torque(v, r.tau_s[k, i], m.friction.theta, m.friction.g1, m.friction.g2)
            delta = sum(C[i][j] * r.qdd_link[k, j] for j in range(i)) + dv[i]
            lhs = m.rotor_inertia * m.gear_ratio * r.thdd[k, i] + F + delta + r.tau_s[k, i] / m.gear_ratio
            assert abs(lhs - r.applied[k, i]) <= 1e-12 * scale, (k, i)
    # the midpoint is thd moved by half a sub-step's acceleration: the predicted one is the first sub-step's
    # but where the friction's sign or the command jumps (seen: 2 % of the shift at the median, 10 % allowed)
    half = 0.5 * (r.t[1] - r.t[0]) / r.substeps
    assert np.median(np.abs(r.thd_friction - (r.thd + half * r.thdd))) < 0.1 * np.median(half * np.abs(r.thdd))
    if scenario_file is not None:
        # the velocity part of eq (13) really acts on module 3
        C, dv = coupling_terms(r.q_link[-1].tolist(), r.qd_link[-1].tolist(), p)
        assert abs(dv[2]) > 0.0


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
        assert fault.level is not None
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
    # the two runs simulated together (the batch is each run alone: tests/sim_bus/test_batch.py)
    runs = simulate_batch([sc.model_copy(update={"duration": 40.0, "seed": seed}) for seed in (5, 6)], robot)
    cfg = calibrate_logs([runs.log(0)], robot, base, initial_scales=[(1.3, 0.7, 1.3, 0.7), (0.7, 1.3, 0.7, 1.3)])
    _, summaries = detect_log(runs.log(1), robot, cfg)
    assert [s.module for s in summaries] == [1, 2, 3]
    assert all(s.first_fault_time is None for s in summaries), summaries


def test_plant_stays_out_of_the_agent_and_supervisor_imports() -> None:
    code = (
        "import sys, json; import module_agent, module_agent.offline, module_agent.replay, supervisor, mrr_cli.main; "
        "print(json.dumps([m for m in ('pinocchio', 'matplotlib') if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == []


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("faults:\n  - {module: 1, kind: melt, onset: 1.0}\n", "faults.0.kind"),
        ("faults:\n  - {module: 1, kind: saturation, onset: 1.0}\n", "a saturation fault needs a level"),
        ("faults:\n  - {module: 1, kind: ramp, onset: 2.0, end: 1.0}\n", "end must be after onset"),
        ("seed: -3\n", "seed"),
        ("trajectories:\n  1: {amplitudes: [1.0], frequencies: [1.0, 2.0]}\n", "same length"),
        ("dt: 0.001\n", "dt: unknown key"),
    ],
)
def test_bad_scenario_files_name_the_field(tmp_path, text: str, field: str) -> None:
    from mrr_contract.errors import ConfigError

    path = tmp_path / "sc.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(path) in str(info.value) and field in str(info.value)


def test_a_fault_or_trajectory_on_a_missing_module_is_named() -> None:
    from mrr_contract.errors import ConfigError

    with pytest.raises(ConfigError, match=r"faults\.0\.module"):
        simulate(ScenarioConfig(duration=0.1, faults=[FaultConfig(module=3, kind="free_swing", onset=0.0)]))
    with pytest.raises(ConfigError, match=r"trajectories\.5"):
        trajectories = {5: {"amplitudes": [0.1], "frequencies": [1.0]}}
        simulate(ScenarioConfig.model_validate({"duration": 0.1, "trajectories": trajectories}))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "--scenario", "nope.yaml", "--out", "x.csv"], "nope.yaml: invalid configuration"),
        (["simulate", "--scenario", "SC", "--out", "x.csv", "--seed", "-3"], "must be an integer >= 0"),
        (["reproduce", "--out", "afile"], "argument --out: 'afile' is a file; give a folder to write into"),
        (["reproduce", "--detector", "UNCALIBRATED"], "modules.1.rho_c: missing"),  # checked before any run
    ],
)
def test_bad_simulate_and_reproduce_arguments_exit_2(tmp_path, args, message) -> None:
    (tmp_path / "afile").write_text("x")
    named = {
        "SC": str(default_config_path("scenarios/paper_fault_free.yaml")),
        "UNCALIBRATED": str(default_config_path("detectors/paper_settings.yaml")),
    }
    args = [named.get(a, a) for a in args]
    out = subprocess.run(
        [sys.executable, "-m", "mrr_cli", *args], capture_output=True, text=True, cwd=tmp_path, check=False
    )
    assert out.returncode == 2, out.stderr
    assert message in out.stderr, out.stderr


def test_a_diverged_plant_is_an_error_naming_the_time_and_module_not_a_nan_sample() -> None:
    from mrr_contract.errors import PlantDivergedError
    from sim_bus.live import LiveRobot

    live = LiveRobot(load_robot_config(default_config_path("robots/paper_two_link_plus.yaml")), 2, ScenarioConfig())
    for _ in range(10):
        live.step()
    live.plant.qd[1] = float("nan")  # as the state becomes when a scenario drives the plant out of its range
    with pytest.raises(PlantDivergedError, match=r"t=0\.010 s \(module 2"):
        live.step()


def test_the_chain_runs_on_down_to_its_base_module_alone_and_grows_again() -> None:
    # a one-joint chain: pinocchio's Jacobian comes as a vector there (the unplug of module 2 used to fail
    # half-way and leave the running bus stepping a chain of two ids over one joint)
    from sim_bus.live import LiveRobot

    live = LiveRobot(load_robot_config(default_config_path("robots/paper_two_link_plus.yaml")), 2, ScenarioConfig())
    for _ in range(10):
        live.step()
    live.unplug(2)
    assert live.module_ids == [1]
    out = [live.step() for _ in range(500)][-1]
    assert [s.module for s in out] == [1] and all(np.isfinite([s.q, s.qd, s.tau_cmd, s.tau_s]).all() for s in out)
    assert live.plug() == 2 and live.plug() == 3
    assert [s.module for s in live.step()] == [1, 2, 3]


# ---------------------------------------------------------------- a plant that disagrees with the model
def test_an_actuator_delivers_no_more_than_its_torque_limit() -> None:
    # module 1 limited to 0.05 Nm: its controller asks more on the paper's motion, the plant gets 0.05 at most
    robot = load_robot_config()
    data = robot.model_dump()
    data["modules"][0]["torque_limit"] = 0.05
    limited = type(robot).model_validate(data)
    r = simulate(ScenarioConfig(duration=1.0, noise=QUIET), limited)
    assert np.max(np.abs(r.command[:, 0])) > 0.05
    assert np.max(np.abs(r.applied[:, 0])) <= 0.05
    np.testing.assert_array_equal(r.applied[:, 1], r.command[:, 1])  # module 2's limit, 2 Nm, is not reached


def test_the_controller_feeds_forward_its_share_of_the_nominal_friction() -> None:
    from mrr_contract.friction import friction
    from mrr_contract.scenario import ControllerConfig
    from sim_bus.control import JointTorqueController
    from sim_bus.trajectory import default_trajectory

    module = load_robot_config().modules[0]
    full, share = (
        JointTorqueController(module, default_trajectory(1), ControllerConfig(feedforward_scale=k)) for k in (1.0, 0.7)
    )
    t, q, qd, tau_s = 0.4, 0.1, 0.5, 0.8
    qd_d = default_trajectory(1)(t)[1]
    f = module.friction
    F = friction(qd_d, tau_s, f.theta, f.g1, f.g2)
    assert full.command(t, q, qd, tau_s) - share.command(t, q, qd, tau_s) == pytest.approx(0.3 * F, rel=1e-12)


def test_the_plant_takes_the_scenarios_truth_and_the_controllers_the_robot_file() -> None:
    # friction 1.5x and rotor inertia 1.2x on module 1: the motor side holds at the true values, not the file's
    # (exact to 1e-12 of the command's scale, as the nominal case), while the controller still commands nominally
    truth = {"modules": {1: {"rotor_inertia": 1.2, "friction": {"B": 1.5, "Fc": 1.5, "Fs": 1.5}}}}
    sc = ScenarioConfig.model_validate({"duration": 0.3, "noise": QUIET.model_dump(), "plant": truth})
    robot = load_robot_config()
    r = simulate(sc, robot)
    m = robot.modules[0]
    f = m.friction
    true_theta = (1.5 * f.B, 1.5 * f.Fc, 1.5 * f.Fs, f.Ftau)
    I_m = 1.2 * m.rotor_inertia
    scale = np.max(np.abs(r.applied))
    for k in range(0, r.t.size, 10):
        F = friction_torque(r.thd_friction[k, 0], r.tau_s[k, 0], true_theta, f.g1, f.g2)
        lhs = I_m * m.gear_ratio * r.thdd[k, 0] + F + r.tau_s[k, 0] / m.gear_ratio  # delta_1 = 0: the base
        assert abs(lhs - r.applied[k, 0]) <= 1e-12 * scale, k
    nominal = simulate(ScenarioConfig(duration=0.3, noise=QUIET), robot)
    assert not np.allclose(r.tau_s[:, 0], nominal.tau_s[:, 0], rtol=1e-3)


def test_a_payload_loads_its_link_from_pickup_to_release() -> None:
    # 0.3 kg at the tip of link 2 from 0.1 s to 0.2 s: the run is the unloaded one up to the pickup; the sensor
    # of joint 2 carries more while the mass is on; and the link is back to its own inertia afterwards
    payload = {"module": 2, "mass": 0.3, "com": [0.25, 0.0, 0.0], "at": 0.1, "until": 0.2}
    sc = ScenarioConfig.model_validate({"duration": 0.3, "noise": QUIET.model_dump(), "plant": {"payloads": [payload]}})
    loaded = simulate(sc)
    free = simulate(ScenarioConfig(duration=0.3, noise=QUIET))
    before, during = loaded.t <= 0.1, (loaded.t > 0.12) & (loaded.t < 0.2)
    np.testing.assert_array_equal(loaded.tau_s[before], free.tau_s[before])
    extra = np.sqrt(np.mean((loaded.tau_s[during, 1] - free.tau_s[during, 1]) ** 2))
    assert extra > 0.1 * np.sqrt(np.mean(free.tau_s[during, 1] ** 2))
    from sim_bus.simulate import assemble

    loop = assemble(load_robot_config(), sc)
    own = loop.plant.p.model.inertias[2].mass
    loop.carry(0.15)
    assert loop.plant.p.model.inertias[2].mass == pytest.approx(own + 0.3)
    loop.carry(0.25)
    assert loop.plant.p.model.inertias[2].mass == pytest.approx(own)


@pytest.mark.parametrize(
    ("plant", "field"),
    [
        ({"modules": {5: {"link_mass": 2.0}}}, "plant.modules.5"),
        ({"payloads": [{"module": 4, "mass": 1.0}]}, "plant.payloads.0.module"),
    ],
)
def test_a_truth_or_payload_on_a_missing_module_is_named(plant: dict[str, object], field: str) -> None:
    from mrr_contract.errors import ConfigError

    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        simulate(ScenarioConfig.model_validate({"duration": 0.1, "plant": plant}))


def test_the_live_bus_carries_the_scenarios_payloads_too() -> None:
    from sim_bus.live import LiveRobot

    inventory = load_robot_config(default_config_path("robots/paper_two_link_plus.yaml"))
    payload = {"module": 2, "mass": 0.3, "com": [0.25, 0.0, 0.0], "at": 0.05}
    sc = ScenarioConfig.model_validate({"noise": QUIET.model_dump(), "plant": {"payloads": [payload]}})
    loaded, free = LiveRobot(inventory, 2, sc), LiveRobot(inventory, 2, ScenarioConfig(noise=QUIET))
    for _ in range(150):
        a, b = loaded.step(), free.step()
    assert abs(a[1].tau_s - b[1].tau_s) > 1e-3
