"""The prescribed-motion generator satisfies the paper's motor-side model exactly."""

from __future__ import annotations

import numpy as np
import pytest

from mrr_contract.config import load_robot_config
from mrr_contract.friction import friction_torque
from sim_bus.prescribed import AdditiveFault, PrescribedMotion, synthesize_robot_log


def test_motor_side_eq_1_2_and_14_hold() -> None:
    robot = load_robot_config()
    fault = AdditiveFault(module=2, kind="ramp", onset=1.0, size=0.5, end=1.5)
    log = synthesize_robot_log(robot, PrescribedMotion(duration=2.0, faults=(fault,)))
    t = log.t[log.module == 1]
    qdd = [tr.evaluate(t)[2] for tr in PrescribedMotion().trajectories]
    for i, m in enumerate(robot.modules):
        rows = log.module == m.id
        qd, tau_s, tau = log.qd[rows], log.tau_s[rows], log.tau_cmd[rows]
        F = friction_torque(qd, tau_s, m.friction.theta, m.friction.g1, m.friction.g2)
        delta = m.rotor_inertia * qdd[0] if i == 1 else 0.0  # eq (13), parallel axes
        zeta = tau - (m.rotor_inertia * m.gear_ratio * qdd[i] + F + delta + tau_s / m.gear_ratio)
        want = fault.zeta(t) if m.id == 2 else np.zeros_like(t)
        np.testing.assert_allclose(zeta, want, atol=1e-15)


def test_noise_is_seeded() -> None:
    robot = load_robot_config()
    a, b, c = (
        synthesize_robot_log(robot, PrescribedMotion(duration=0.1, velocity_noise=1e-3, seed=s)) for s in (1, 1, 2)
    )
    np.testing.assert_array_equal(a.qd, b.qd)
    assert not np.array_equal(a.qd, c.qd)


def test_non_parallel_axes_are_refused() -> None:
    robot = load_robot_config()
    data = robot.model_dump()
    data["modules"][1]["joint_axis"] = [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="parallel"):
        synthesize_robot_log(type(robot).model_validate(data))
