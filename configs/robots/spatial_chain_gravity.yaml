# A spatial chain of four modules with Table I's actuators under gravity: yaw, pitch, pitch, roll, light
# links (0.35, 0.3, 0.25, 0.15 kg; 0.1 m column, 0.15 and 0.12 m arms, a 0.06 m wrist housing). Stretched out
# horizontally, gravity loads joint 2 with about 1.2 Nm: g(tau_s) = 1 + 4.9 |tau_s| + 0.6 tau_s^2 reaches
# 8, the Coulomb friction (0.11 Nm at the rotor) is then ten times the gravity torque it carries (0.012 Nm):
# the joint cannot be back-driven, it locks when its actuator lets go (paper-notes, "a faithful
# simulation"). docs/evaluation.md says what the detector sees there.
name: spatial_chain_gravity
gravity: [0.0, 0.0, -9.81]
modules:
  - id: 1
    name: yaw
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.12, Fc: 0.015, Fs: 0.0152, Ftau: 100.0, g1: 4.9, g2: 0.6}
    joint_axis: [0.0, 0.0, 1.0]
    joint_range: [-2.5, 2.5]
    torque_limit: 1.0
    link: {mass: 0.35, com: [0.0, 0.0, 0.05], inertia: [4.0e-4, 4.0e-4, 1.0e-4], child_offset: [0.0, 0.0, 0.1]}
  - id: 2
    name: shoulder pitch
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.12, Fc: 0.015, Fs: 0.0152, Ftau: 100.0, g1: 4.9, g2: 0.6}
    joint_axis: [0.0, 1.0, 0.0]
    joint_range: [-1.5, 1.5]
    torque_limit: 1.0
    link: {mass: 0.3, com: [0.075, 0.0, 0.0], inertia: [5.0e-5, 6.0e-4, 6.0e-4], child_offset: [0.15, 0.0, 0.0]}
  - id: 3
    name: elbow pitch
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [0.0, 1.0, 0.0]
    joint_range: [-2.0, 2.0]
    torque_limit: 1.0
    link: {mass: 0.25, com: [0.06, 0.0, 0.0], inertia: [4.0e-5, 3.5e-4, 3.5e-4], child_offset: [0.12, 0.0, 0.0]}
  - id: 4
    name: wrist roll
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [1.0, 0.0, 0.0]
    joint_range: [-2.5, 2.5]
    torque_limit: 1.0
    link: {mass: 0.15, com: [0.03, 0.0, 0.01], inertia: [1.0e-3, 1.0e-3, 1.0e-3], child_offset: [0.06, 0.0, 0.0]}
