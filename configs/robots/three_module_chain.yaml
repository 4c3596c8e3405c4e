# A three-module chain with non-parallel joint axes (yaw, pitch, roll) and light links:
# the coupling of eq (13) includes the velocity terms z_3 . (z_1 x z_2) qd_1 qd_2.
# Actuators of Table I; links small and light, the last one a module housing (roll inertia 1e-3).
name: three_module_chain
modules:
  - id: 1
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.12, Fc: 0.015, Fs: 0.0152, Ftau: 100.0, g1: 4.9, g2: 0.6}
    joint_axis: [0.0, 0.0, 1.0]
    link: {mass: 0.4, com: [0.1, 0.0, 0.0], inertia: [5.0e-5, 1.5e-3, 1.5e-3], child_offset: [0.2, 0.0, 0.0]}
  - id: 2
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [0.0, 1.0, 0.0]
    link: {mass: 0.3, com: [0.08, 0.0, 0.0], inertia: [4.0e-5, 7.0e-4, 7.0e-4], child_offset: [0.16, 0.0, 0.0]}
  - id: 3
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [1.0, 0.0, 0.0]
    link: {mass: 0.3, com: [0.05, 0.0, 0.03], inertia: [1.0e-3, 1.0e-3, 1.0e-3], child_offset: [0.1, 0.0, 0.0]}
