"""The plant's own truth models against closed forms, their two forms against each other, and the closed loop.

Each truth model is checked against what its form implies on its own: LuGre's steady state and presliding
stiffness, a warm-up's time constant, a torque constant, a sensor's gain and offset, an encoder's counts,
the stamps' jitter and losses. The plant never imports the model's friction (:mod:`mrr_contract.friction`,
the detector's and the controllers'): that is what keeps its truth outside the detector's class.
"""

from __future__ import annotations

import ast
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from mrr_contract.config import default_config_path, load_robot_config
from mrr_contract.friction import friction
from mrr_contract.realism import RealismConfig, merge_realism
from mrr_contract.scenario import ModuleTruth, PlantConfig, ScenarioConfig
from sim_bus.batch import simulate_batch
from sim_bus.simulate import simulate
from sim_bus.truth import (
    JointTruth,
    PlantTruth,
    friction_eq4,
    friction_eq4_array,
    joint_truth,
    lugre,
    lugre_array,
    lugre_steady_state,
    ripple,
    ripple_array,
)

ROOT = Path(__file__).resolve().parents[2]
# Table I's joint 1 (rotor side), and its M = I_m gamma [kg m^2]
B, FC, FS, FTAU, G1, G2 = 0.12, 0.015, 0.0152, 100.0, 4.9, 0.6
M = 1.68e-5 * 101


def lugre_joint(**friction_fields: float) -> JointTruth:
    cfg = RealismConfig.model_validate({"friction": {"model": "lugre", **friction_fields}})
    return joint_truth((B, FC, FS, FTAU), G1, G2, M, 101.0, cfg)


def drive(
    j: JointTruth, v: float, tau_s: float, seconds: float, h: float = 2.5e-4, z: float = 0.0
) -> tuple[float, float]:
    """LuGre at a held velocity and load for ``seconds``: the last torque and ``z``."""
    F = 0.0
    for _ in range(round(seconds / h)):
        F, z = lugre(z, v, tau_s, j.B, j.Fc, j.Fs, j.g1, j.g2, j.sigma0, j.sigma1, j.vs, j.delta, h)
    return F, z


# ---------------------------------------------------------------- the plant's own eq (4)-(6)
@settings(max_examples=300, deadline=None)
@given(st.floats(-5.0, 5.0), st.floats(-10.0, 10.0))
def test_the_plants_eq4_is_the_models_eq4_written_apart(v: float, tau_s: float) -> None:
    """The in-class truth: the same equation as mrr_contract.friction, but code of its own."""
    want = friction(v, tau_s, (B, FC, FS, FTAU), G1, G2)
    assert friction_eq4(v, tau_s, B, FC, FS, FTAU, G1, G2) == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_float_and_array_forms_agree() -> None:
    rng = np.random.default_rng(7)
    n = 200
    v, tau_s, th = rng.normal(0, 1.0, n), rng.normal(0, 2.0, n), rng.uniform(-3, 3, n)
    z = rng.normal(0, 2e-4, n)
    j = lugre_joint(stribeck_shape=0.7)
    arr = lambda x: np.full(n, x)  # noqa: E731
    F_eq4 = friction_eq4_array(v, tau_s, arr(B), arr(FC), arr(FS), arr(FTAU), arr(G1), arr(G2))
    F_l, z_l = lugre_array(
        z, v, tau_s, arr(B), arr(FC), arr(FS), arr(G1), arr(G2), arr(j.sigma0), arr(j.sigma1), arr(j.vs),
        arr(j.delta), 2.5e-4,
    )  # fmt: skip
    F_r = ripple_array(th, arr(101.0), arr(0.003), arr(0.001), arr(0.3), arr(1.2))
    for k in range(n):
        assert F_eq4[k] == pytest.approx(friction_eq4(v[k], tau_s[k], B, FC, FS, FTAU, G1, G2), rel=1e-12)
        got = lugre(z[k], v[k], tau_s[k], B, FC, FS, G1, G2, j.sigma0, j.sigma1, j.vs, j.delta, 2.5e-4)
        assert (F_l[k], z_l[k]) == pytest.approx(got, rel=1e-12, abs=1e-18)
        assert F_r[k] == pytest.approx(ripple(th[k], 101.0, 0.003, 0.001, 0.3, 1.2), rel=1e-12, abs=1e-18)


# ---------------------------------------------------------------- LuGre
@pytest.mark.parametrize("delta", [0.5, 1.0, 2.0])
@pytest.mark.parametrize(("v", "tau_s"), [(0.02, 0.0), (0.1, 0.5), (-0.3, -1.0), (2.0, 0.2)])
def test_lugre_slides_to_its_steady_state(delta: float, v: float, tau_s: float) -> None:
    """At a constant velocity the bristles settle: F = g(v) sgn(v) + B v (Canudas de Wit et al. 1995, eq (6))."""
    j = lugre_joint(stribeck_shape=delta)
    # the bristles relax at sigma0 |v| / s(v): 40 of its time constants
    seconds = 40.0 * (j.Fc + j.Fs) / (j.sigma0 * abs(v))
    F, _ = drive(j, v, tau_s, seconds)
    want = lugre_steady_state(v, tau_s, j.B, j.Fc, j.Fs, j.g1, j.g2, j.vs, j.delta)
    assert F == pytest.approx(want, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.0, 3.0).filter(lambda x: abs(x) > 1e-3), st.floats(-3.0, 3.0))
def test_lugre_with_eq4s_shape_has_eq4_as_its_steady_state(v: float, tau_s: float) -> None:
    """delta = 2 and vs = 1 / sqrt(Ftau): the closed form is eq (4)-(6)'s curve."""
    j = lugre_joint()
    got = lugre_steady_state(v, tau_s, j.B, j.Fc, j.Fs, j.g1, j.g2, j.vs, j.delta)
    assert got == pytest.approx(friction_eq4(v, tau_s, B, FC, FS, FTAU, G1, G2), rel=1e-12)


def test_lugre_presliding_is_a_spring_of_stiffness_sigma0_up_to_the_breakaway() -> None:
    """From rest, a small displacement x gives F ~ sigma0 x (no load: lam = 1); presliding = Fc / sigma0."""
    j = lugre_joint(presliding=2e-4, damping=0.0)
    assert j.sigma0 == pytest.approx(FC / 2e-4)
    v, h = 1e-4, 2.5e-4  # slow enough that z ~ x (|v| sigma0 / s << 1 / x-time)
    z, F = 0.0, 0.0
    x = 0.0
    while x < 0.1 * 2e-4:
        F, z = lugre(z, v, 0.0, 0.0, FC, FS, G1, G2, j.sigma0, j.sigma1, j.vs, j.delta, h)
        x += v * h
    # dz/dx = 1 - sigma0 z / s: within 10 % of the break-away, F stays within 6 % of sigma0 x
    assert F == pytest.approx(j.sigma0 * x, rel=0.06)
    assert F < j.sigma0 * x


def test_lugre_shows_hysteresis_and_never_flips_at_once() -> None:
    """After a reversal the friction passes through zero over the presliding displacement, not at once."""
    j = lugre_joint(presliding=2e-4)
    _, z = drive(j, 0.5, 0.0, 0.05)
    h = 2.5e-4
    F, z = lugre(z, -0.5, 0.0, 0.0, FC, FS, G1, G2, j.sigma0, j.sigma1, j.vs, j.delta, h)
    # one sub-step after the reversal, a displacement of 0.5 * h = 1.25e-4 rad: not yet the opposite level
    assert -FC < F < FC
    F, z = drive(j, -0.5, 0.0, 0.01, z=z)
    assert F == pytest.approx(lugre_steady_state(-0.5, 0.0, j.B, FC, FS, G1, G2, j.vs, j.delta), rel=1e-6)


def test_the_load_scales_the_bristles_force() -> None:
    """The load factor of eq (6) scales the whole bristle force: presliding displacement independent of load."""
    j = lugre_joint()
    _, z0 = drive(j, 0.5, 0.0, 0.05)
    _, z3 = drive(j, 0.5, 3.0, 0.05)
    assert z3 == pytest.approx(z0, rel=1e-12)


# ---------------------------------------------------------------- temperature, actuator, sensors, timing
def truth_of(realism: dict[str, object], n: int = 1) -> PlantTruth:
    cfg = RealismConfig.model_validate(realism)
    return PlantTruth([[joint_truth((B, FC, FS, FTAU), G1, G2, M, 101.0, cfg) for _ in range(n)]])


def test_a_cold_start_warms_up_with_its_time_constant() -> None:
    tr = truth_of({"thermal": {"start": -25.0, "operating": 5.0, "warm_up": 300.0, "viscous": 0.02, "coulomb": 0.01}})
    assert tr.temperature(0.0)[0, 0] == pytest.approx(-25.0)
    # one time constant: 1 - 1/e of the way from start to operating
    assert tr.temperature(300.0)[0, 0] == pytest.approx(5.0 - 30.0 / math.e)
    assert tr.temperature(1e5)[0, 0] == pytest.approx(5.0)
    tr.at(0.0)
    assert tr.B_t[0, 0] == pytest.approx(B * math.exp(0.02 * 25.0))
    assert tr.Fc_t[0, 0] == pytest.approx(FC * math.exp(0.01 * 25.0))
    assert tr.Fs_t[0, 0] == pytest.approx(FS * math.exp(0.01 * 25.0))


def test_a_slow_drift_over_hours() -> None:
    tr = truth_of({"thermal": {"drift": 3.0, "drift_period": 7200.0, "drift_phase": 0.0}})
    assert tr.temperature(1800.0)[0, 0] == pytest.approx(3.0)  # a quarter period
    assert tr.temperature(5400.0)[0, 0] == pytest.approx(-3.0)


def test_the_actuator_delivers_k_times_its_command_and_k_drifts_with_temperature() -> None:
    tr = truth_of({"actuator": {"torque_constant": 0.92, "temperature": -1e-3}, "thermal": {"start": -20.0}})
    tr.at(0.0)
    assert tr.delivered(np.array([[0.5]]))[0, 0] == pytest.approx(0.5 * 0.92 * (1.0 + 0.02))


def test_the_torque_sensor_reads_gain_offset_and_creep() -> None:
    tr = truth_of({"torque_sensor": {"gain": 1.02, "offset": 0.01, "drift": 0.036}})
    tr.at(100.0)
    one = np.array([[0.0]])
    _, _, ts = tr.measure(one, one, np.array([[2.0]]), one, one, 1e-3)
    # drift 0.036 Nm/h: 1e-3 Nm after 100 s
    assert ts[0, 0] == pytest.approx(1.02 * 2.0 + 0.01 + 0.001)


def test_an_encoder_reads_counts_and_their_difference() -> None:
    counts = 4096
    tr = truth_of({"encoder": {"counts": counts}})
    unit = 2.0 * math.pi / counts / 101.0
    dt = 1e-3
    th0 = 123.4 * unit
    tr.start_encoders(np.array([[th0]]), np.array([[0.0]]), dt)
    zero = np.zeros((1, 1))
    th1 = th0 + 2.7 * unit  # moved 2.7 counts in one sample
    q, qd, _ = tr.measure(np.array([[th1]]), np.array([[9.9]]), zero, np.array([[5.0]]), zero, dt)
    assert q[0, 0] == pytest.approx(math.floor(th1 / unit) * unit)
    # floor(126.1) - floor(123.4) = 3 counts, whatever the true velocity and the Gaussian noise
    assert qd[0, 0] == pytest.approx(3 * unit / dt)


def test_stamps_jitter_within_the_interval_and_samples_are_lost_at_their_rate() -> None:
    tr = truth_of({"timing": {"jitter": 2e-4, "drop": 0.05}}, n=2)
    T, dt = 20000, 1e-3
    stamps, kept = tr.timing([11], T, dt)
    assert stamps is not None and kept is not None
    err = stamps[:, 0] - (np.arange(T) * dt)[:, None]
    assert np.abs(err).max() <= 0.4 * dt + 1e-15 and err.std() == pytest.approx(2e-4, rel=0.05)
    assert np.all(np.diff(stamps[:, 0], axis=0) > 0)
    # 40 000 samples at 5 %: 2000 lost, within 5 standard deviations
    assert abs((~kept).sum() - 2000) < 5 * math.sqrt(2000)
    again, _ = tr.timing([11], T, dt)
    assert again is not None and np.array_equal(stamps, again)  # from the seed


def test_the_in_class_truth_needs_nothing_of_the_rest() -> None:
    assert truth_of({}).in_class
    assert truth_of({"thermal": {"start": 0.0}, "timing": {"jitter": 0.0}}).in_class
    sections: list[dict[str, object]] = [
        {"encoder": {}},
        {"friction": {"model": "lugre"}},
        {"actuator": {"torque_constant": 0.9}},
    ]
    for section in sections:
        assert not truth_of(section).in_class
        assert not RealismConfig.model_validate(section).in_class


# ---------------------------------------------------------------- configuration
def test_layers_merge_field_by_field() -> None:
    robot = RealismConfig.model_validate({"thermal": {"start": -20.0, "warm_up": 100.0}, "encoder": {"counts": 4096}})
    plant = RealismConfig.model_validate({"thermal": {"warm_up": 300.0}})
    module = RealismConfig.model_validate({"friction": {"model": "lugre"}})
    got = merge_realism(robot, plant, module)
    assert got.thermal is not None and (got.thermal.start, got.thermal.warm_up) == (-20.0, 300.0)
    assert got.encoder is not None and got.encoder.counts == 4096
    assert got.friction is not None and got.friction.model == "lugre"
    truth = PlantConfig(realism=plant, modules={2: ModuleTruth(realism=module)})
    assert truth.realism_of(2, robot) == got
    assert truth.realism_of(1, robot).friction is None


@pytest.mark.parametrize(
    ("section", "field"),
    [
        ({"friction": {"model": "maxwell"}}, "friction.model"),
        ({"friction": {"presliding": -1e-4}}, "friction.presliding"),
        ({"actuator": {"torque_constant": 2.0}}, "actuator.torque_constant"),
        ({"timing": {"drop": 1.0}}, "timing.drop"),
        ({"encoder": {"counts": 3}}, "encoder.counts"),
        ({"thermal": {"warm_up": 0.0}}, "thermal.warm_up"),
        ({"ripple": {"harmonic": 0.1}}, "ripple.harmonic"),
    ],
)
def test_a_bad_truth_is_refused_naming_its_field(section: dict[str, object], field: str) -> None:
    with pytest.raises(ValidationError) as err:
        RealismConfig.model_validate(section)
    assert field in ".".join(str(p) for p in err.value.errors()[0]["loc"])


# ---------------------------------------------------------------- the plant keeps apart from the model
PLANT_MODULES = ["chain", "truth", "_plant_kernels", "batch", "simulate", "live", "service", "faults", "trajectory"]


@pytest.mark.parametrize("name", PLANT_MODULES)
def test_the_plant_never_imports_the_models_friction(name: str) -> None:
    """Only the controllers (sim_bus.control: the user's model, the robot file's) and the prescribed-motion
    generator (an in-model oracle for the detector's tests) may use mrr_contract.friction or the detector."""
    tree = ast.parse((ROOT / "sim_bus" / f"{name}.py").read_text(encoding="utf-8"))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
            imported |= {f"{node.module}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
    assert not {m for m in imported if m.startswith(("mrr_contract.friction", "module_agent"))}


# ---------------------------------------------------------------- the closed loop under each truth
CONDITIONS = {
    "lugre": {"friction": {"model": "lugre", "presliding": 2e-4, "stribeck_shape": 1.0}},
    "viscous warm-up": {"thermal": {"start": -25.0, "warm_up": 60.0, "coulomb": 0.0}},
    "coulomb warm-up": {"thermal": {"start": -3.0, "warm_up": 60.0, "viscous": 0.0}},
    "ripple": {"ripple": {"wave_generator": 0.2, "output": 0.1, "wave_generator_phase": 1.0}},
    "torque constant": {"actuator": {"torque_constant": 0.9}},
    "sensor": {"torque_sensor": {"gain": 1.02, "offset": 0.01, "drift": 0.1}},
    "encoder": {"encoder": {"counts": 16384}},
    "timing": {"timing": {"jitter": 2e-5, "drop": 0.01}},
}


@pytest.mark.slow
@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_the_closed_loop_stays_sane(condition: str) -> None:
    """Two seconds of the paper's robot: bounded, tracking within 0.1 rad, loads within 3 x the in-class run's
    (the figures of docs/realism.md for 120 s)."""
    path = str(default_config_path("robots/paper_two_link.yaml"))
    base = ScenarioConfig(robot=path, duration=2.0, seed=4)
    real = base.model_copy(update={"plant": PlantConfig(realism=RealismConfig.model_validate(CONDITIONS[condition]))})
    ref, got = simulate(base), simulate(real)
    assert np.all(np.isfinite(got.tau_s))
    assert np.abs(got.q_link - got.q_des).max() < 0.1
    assert np.abs(got.tau_s).max() < 3.0 * np.abs(ref.tau_s).max()


def test_the_batch_and_the_single_run_agree_under_realism() -> None:
    path = str(default_config_path("robots/paper_two_link.yaml"))
    robot = load_robot_config(path)
    every = merge_realism(*(RealismConfig.model_validate(c) for c in CONDITIONS.values()))
    scenarios = [
        ScenarioConfig(name="all", robot=path, duration=0.5, seed=5, substeps=8, plant=PlantConfig(realism=every)),
        ScenarioConfig(
            name="lugre on 2",
            robot=path,
            duration=0.5,
            seed=6,
            substeps=8,
            plant=PlantConfig(modules={2: ModuleTruth(realism=RealismConfig.model_validate(CONDITIONS["lugre"]))}),
        ),
        ScenarioConfig(name="in class", robot=path, duration=0.5, seed=7, substeps=8),
    ]
    batch = simulate_batch(scenarios, robot)
    for r, sc in enumerate(scenarios):
        alone = simulate(sc, robot)
        # the same arithmetic in another order: rounding, amplified by the stiff sensor springs over 500 samples
        np.testing.assert_allclose(batch.tau_cmd[:, r], alone.command, rtol=1e-7, atol=1e-9)
        log_b, log_a = batch.log(r), alone.log
        assert np.array_equal(log_b.t, log_a.t) and np.array_equal(log_b.module, log_a.module)
        np.testing.assert_allclose(log_b.qd, log_a.qd, rtol=1e-7, atol=1e-9)
    assert len(batch.log(0)) < 2 * len(batch.t)  # the lost samples are not in the log


def test_the_live_bus_runs_the_truth_and_keeps_it_across_a_hot_plug() -> None:
    """mrr sim's robot: LuGre bristles and encoder counts survive a plug and an unplug for the modules that stay;
    a lost sample's seq is skipped, as a real module's would be."""
    from sim_bus.live import LiveRobot

    every = merge_realism(*(RealismConfig.model_validate(c) for c in CONDITIONS.values()))
    inventory = load_robot_config(default_config_path("robots/paper_two_link_plus.yaml"))
    live = LiveRobot(inventory, 2, ScenarioConfig(plant=PlantConfig(realism=every), seed=3))
    seen: dict[int, list[int]] = {}
    for _ in range(300):
        for s in live.step():
            seen.setdefault(s.module, []).append(s.seq)
            assert math.isfinite(s.qd + s.tau_s + s.tau_cmd)
    z_before = list(live.plant.z)
    live.plug()
    assert live.plant.z[:2] == z_before  # the modules that stay keep their bristles
    for _ in range(300):
        live.step()
    live.unplug(live.module_ids[-1])
    for _ in range(100):
        for s in live.step():
            assert math.isfinite(s.qd + s.tau_s)
    gaps = [b - a for seqs in seen.values() for a, b in itertools.pairwise(seqs)]
    assert min(gaps) == 1 and max(gaps) >= 2  # 1 % of 600 samples lost: some seq skipped
