"""The plant: energy bookkeeping, the f(t, x, u, params) form, pinocchio against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrr_contract.config import default_config_path, load_robot_config
from sim_bus.chain import (
    ChainPlant,
    RotorGeometry,
    accelerations,
    build_chain,
    chain_dynamics,
    coupling_terms,
    energy,
    rotor_geometry,
)

X0 = [0.1, 0.5, 0.1, 0.5, 1.0, -2.0, 1.0, -2.0]  # q, th, qd, thd of the two-link robot


def run_free(
    coupling: bool,
    friction: bool,
    seconds: float = 5.0,
    damping: bool = False,
    substeps: int = 4,
    x0=X0,
    robot: str = "robots/paper_two_link.yaml",
) -> np.ndarray:
    p = build_chain(load_robot_config(default_config_path(robot)), coupling=coupling, friction=friction)
    if not damping:
        p.D = [0.0] * p.n
    plant = ChainPlant(p, x0, substeps=substeps)
    energies = [energy(plant.x, p)]
    for _ in range(round(seconds * 1000)):
        plant.advance([0.0] * p.n, 1e-3)
        energies.append(energy(plant.x, p))
    return np.asarray(energies)


def test_energy_is_conserved_without_input_friction_and_damping() -> None:
    # semi-implicit Euler is symplectic: the energy oscillates within O(h omega) and does not drift.
    # Measured over 5 s at h = 0.25 ms: 1.2e-5 relative. Tolerance 1e-4.
    E = run_free(coupling=False, friction=False)
    assert np.max(np.abs(E - E[0])) < 1e-4 * E[0]
    assert abs(E[-1] - E[0]) < 1e-4 * E[0]


def test_sensor_damping_only_dissipates() -> None:
    # the torque sensor's damper, on a sprung start (th - q = 10 mrad): the spring's oscillation decays,
    # and the energy never climbs above an earlier value by more than the integrator's 1e-5 oscillation
    x0 = [0.1, 0.5, 0.11, 0.49, 0.0, 0.0, 0.0, 0.0]
    E = run_free(coupling=False, friction=False, damping=True, seconds=1.0, x0=x0)
    assert E[-1] < 0.9 * E[0]
    assert np.all(E - np.minimum.accumulate(E) <= 1e-5 * E[0])


@pytest.mark.parametrize(
    ("robot", "x0", "tolerance"),
    [
        # measured over 5 s: 4.3e-6 relative on the planar arm, the same as without the coupling
        ("robots/paper_two_link.yaml", X0, 2e-5),
        # yaw, pitch, roll: gyroscopic terms; measured 3.6e-4 at 8 sub-steps, as without the coupling (the
        # link side's own integration error on non-parallel axes)
        ("robots/three_module_chain.yaml", [0.1] * 6 + [1.0, -2.0, 1.5] * 2, 1e-3),
    ],
)
def test_the_rotors_coupling_both_ways_conserves_the_energy(robot: str, x0: list[float], tolerance: float) -> None:
    # eq (13) on the rotors and its reaction on the links, from one Lagrangian: without input, friction and
    # damping, nothing is lost or gained (the reaction was left out before issue 10, and the energy drifted)
    E = run_free(coupling=True, friction=False, x0=x0, robot=robot, substeps=8, seconds=3.0)
    assert np.max(np.abs(E - E[0])) < tolerance * E[0]
    free = run_free(coupling=False, friction=False, x0=x0, robot=robot, substeps=8, seconds=3.0)
    assert np.max(np.abs(E - E[0])) < 2.0 * np.max(np.abs(free - free[0])) + 1e-9 * E[0]


def test_the_rotor_geometry_derivatives_are_those_of_the_axes() -> None:
    # dA/dq against central differences of A(q) on the yaw-pitch-roll chain (1e-6 steps: 1e-9 absolute)
    p = build_chain(load_robot_config(default_config_path("robots/three_module_chain.yaml")))
    q = np.array([0.3, -0.5, 0.7])
    geom = rotor_geometry(q, p)
    assert geom.dA is not None
    for m in range(3):
        dq = np.zeros(3)
        dq[m] = 1e-6
        diff = (np.array(rotor_geometry(q + dq, p).A) - np.array(rotor_geometry(q - dq, p).A)) / 2e-6
        np.testing.assert_allclose(geom.dA[:, :, m], diff, atol=1e-9)
    # parallel axes: no velocity terms at all
    assert rotor_geometry([0.3, -0.5], build_chain(load_robot_config())).dA is None


def test_the_reaction_is_the_distal_rotors_spin_torque_on_the_planar_arm() -> None:
    # parallel axes: link 1 takes -(u_2 - F_2 - tau_s2 / gamma_2), the torque that spins rotor 2 up
    p = build_chain(load_robot_config(), friction=False)
    q, th, qd, thd = [0.2, 0.4], [0.2002, 0.4001], [0.5, -1.0], [0.5, -1.0]
    u = [0.03, -0.02]
    with_rotors, _, tau_s = accelerations(q, th, qd, thd, u, p, rotor_geometry(q, p))
    zero = RotorGeometry([[0.0, 0.0], [0.0, 0.0]], None)
    import pinocchio as pin

    spin2 = u[1] - tau_s[1] / p.gear_ratio[1]
    want = pin.aba(p.model, p.data, np.array(q), np.array(qd), np.array([tau_s[0] - spin2, tau_s[1]]))
    np.testing.assert_allclose(with_rotors, want, rtol=1e-12)
    without, _, _ = accelerations(q, th, qd, thd, u, p, zero)
    assert abs(with_rotors[0] - without[0]) > 1e-3 * abs(without[0])  # not negligible


def test_friction_only_dissipates() -> None:
    # with friction the energy decreases. The explicit sign() of the Coulomb term can push a little energy
    # back in where a rotor's velocity reverses near standstill; that shrinks with the sub-step (measured
    # with 16 sub-steps: 7e-6 of E0, with 4: 9e-4). Tolerance 5e-5 of E0 at 16 sub-steps.
    E = run_free(coupling=True, friction=True, seconds=3.0, damping=True, substeps=16)
    assert E[-1] < 0.01 * E[0]
    assert np.all(E - np.minimum.accumulate(E) <= 5e-5 * E[0])


def test_f_form_matches_the_integrator_accelerations() -> None:
    p = build_chain(load_robot_config())
    xdot = chain_dynamics(0.0, X0, [0.05, -0.02], p)
    q, th, qd, thd = (X0[k * 2 : (k + 1) * 2] for k in range(4))
    qdd, thdd, _ = accelerations(q, th, qd, thd, [0.05, -0.02], p, rotor_geometry(q, p))
    assert xdot == qd + thd + qdd + thdd


def test_pinocchio_link_side_matches_the_planar_closed_form() -> None:
    # the chain built from the robot file is the planar two-link arm: H(q) qdd + C(q, qd) qd = tau_s
    robot = load_robot_config()
    p = build_chain(robot, coupling=False, friction=False)
    l1, l2 = robot.modules[0].link, robot.modules[1].link
    assert l1 is not None and l2 is not None
    m1, m2, a1 = l1.mass, l2.mass, l1.child_offset[0]
    c1, c2 = l1.com[0], l2.com[0]
    I1, I2 = l1.inertia[2], l2.inertia[2]
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-math.pi, math.pi, 2)
        qd = rng.uniform(-3, 3, 2)
        tau = rng.uniform(-1, 1, 2)
        H11 = I1 + I2 + m1 * c1**2 + m2 * (a1**2 + c2**2 + 2 * a1 * c2 * math.cos(q[1]))
        H12 = I2 + m2 * (c2**2 + a1 * c2 * math.cos(q[1]))
        H22 = I2 + m2 * c2**2
        h = m2 * a1 * c2 * math.sin(q[1])
        bias = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
        want = np.linalg.solve(np.array([[H11, H12], [H12, H22]]), tau - bias)
        # a spring state giving exactly tau as the sensor torques
        K = np.array(p.K)
        th = q + tau / K
        zero = RotorGeometry([[0.0] * 2] * 2, None)
        got, _, tau_s = accelerations(list(q), list(th), list(qd), list(qd), [0.0, 0.0], p, zero)
        np.testing.assert_allclose(tau_s, tau, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_velocity_coupling_of_non_parallel_axes() -> None:
    # eq (13) for i = 3: I_m3 z_3 . (z_1 x z_2) qd_1 qd_2; at q = 0 the axes are z, y, x: z x y = -x
    p = build_chain(load_robot_config("configs/robots/three_module_chain.yaml"))
    C, dv = coupling_terms([0.0, 0.0, 0.0], [2.0, 3.0, 0.0], p)
    assert dv[2] == pytest.approx(p.rotor_inertia[2] * (-1.0) * 2.0 * 3.0)
    assert C[1][0] == pytest.approx(0.0, abs=1e-15)  # z_2 . z_1 = 0
    assert C[2][0] == pytest.approx(0.0, abs=1e-15) and C[2][1] == pytest.approx(0.0, abs=1e-15)


URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.15 0 0"/><mass value="0.6"/>
      <inertia ixx="1.0e-4" ixy="0" ixz="0" iyy="4.5e-3" iyz="0" izz="4.5e-3"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.125 0 0"/><mass value="0.4"/>
      <inertia ixx="5.0e-5" ixy="0" ixz="0" iyy="2.1e-3" iyz="0" izz="2.1e-3"/></inertial>
  </link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-10" upper="10" effort="10" velocity="10"/></joint>
  <joint name="j2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-10" upper="10" effort="10" velocity="10"/></joint>
</robot>
"""


def test_a_urdf_gives_the_same_plant_as_the_module_chain(tmp_path) -> None:
    (tmp_path / "two_link.urdf").write_text(URDF)
    data = load_robot_config().model_dump()
    data["urdf"] = "two_link.urdf"
    for m in data["modules"]:
        m["link"] = None  # the URDF carries the links
    import yaml

    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(data))
    from_urdf = build_chain(load_robot_config(tmp_path / "robot.yaml"))
    from_modules = build_chain(load_robot_config())
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = rng.uniform(-1, 1, 8).tolist()
        u = rng.uniform(-0.1, 0.1, 2).tolist()
        np.testing.assert_allclose(
            chain_dynamics(0.0, x, u, from_urdf), chain_dynamics(0.0, x, u, from_modules), rtol=1e-9, atol=1e-9
        )


def test_a_urdf_with_the_wrong_number_of_joints_is_refused(tmp_path) -> None:
    from mrr_contract.errors import ConfigError

    head, rest = URDF.split('  <link name="link2">')
    joint1 = rest[rest.index('  <joint name="j1"') : rest.index('  <joint name="j2"')]
    (tmp_path / "one.urdf").write_text(head + joint1 + "</robot>\n")
    data = load_robot_config().model_dump()
    data["urdf"] = str(tmp_path / "one.urdf")
    import yaml

    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="1 degrees of freedom; the robot file has 2 modules"):
        build_chain(load_robot_config(tmp_path / "robot.yaml"))


def test_a_branched_urdf_or_other_axes_are_refused(tmp_path) -> None:
    import yaml

    from mrr_contract.errors import ConfigError

    data = load_robot_config().model_dump()
    for m in data["modules"]:
        m["link"] = None
    cases = [
        (
            URDF.replace('<parent link="link1"/><child link="link2"/>', '<parent link="base"/><child link="link2"/>'),
            "not a serial chain",
        ),
        (
            URDF.replace('<origin xyz="0.3 0 0"/><axis xyz="0 0 1"/>', '<origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>'),
            "modules.1.joint_axis",
        ),
    ]
    for k, (text, message) in enumerate(cases):
        (tmp_path / f"r{k}.urdf").write_text(text)
        data["urdf"] = f"r{k}.urdf"
        (tmp_path / f"robot{k}.yaml").write_text(yaml.safe_dump(data))
        with pytest.raises(ConfigError, match=message):
            build_chain(load_robot_config(tmp_path / f"robot{k}.yaml"))


def test_a_robot_without_links_names_the_file_and_entry(tmp_path) -> None:
    import yaml

    from mrr_contract.errors import ConfigError

    data = load_robot_config().model_dump()
    data["modules"][1]["id"] = 9
    data["modules"][1]["link"] = None
    data["ros2"] = None  # its joints name module 2
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        build_chain(load_robot_config(path))
    assert str(path) in str(info.value) and "modules.1.link" in str(info.value)
