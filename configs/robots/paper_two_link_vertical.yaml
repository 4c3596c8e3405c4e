# The paper's two-link MRR robot (Table I). Units: SI, joint space.
# friction: B [Nm s/rad], Fc, Fs [Nm], Ftau [s^2/rad^2] (Table I prints "Nm"; in
# eq (4) it multiplies qd^2), g1 [1/Nm], g2 [1/Nm^2].
# VERTICAL variant: both joints turn about horizontal axes and gravity loads the joints with
# up to ~2.5 Nm at joint 1; by eq (6) its Coulomb friction then grows ~17x, which is why the
# default robot is the horizontal one.
# link / torque_sensor are for the simulated plant (sim_bus); Table I does not give them.
name: paper_two_link_vertical
modules:
  - id: 1
    name: base joint
    rotor_inertia: 1.68e-5   # I_m [kg m^2]
    gear_ratio: 101          # gamma [-]
    friction: {B: 0.12, Fc: 0.015, Fs: 0.0152, Ftau: 100.0, g1: 4.9, g2: 0.6}
    joint_axis: [0.0, 1.0, 0.0]
    link: {mass: 0.6, com: [0.15, 0.0, 0.0], inertia: [1.0e-4, 4.5e-3, 4.5e-3], child_offset: [0.3, 0.0, 0.0]}
    torque_sensor: {stiffness: 2000.0, damping: 2.0}   # [Nm/rad], [Nm s/rad]
  - id: 2
    name: elbow joint
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [0.0, 1.0, 0.0]
    link: {mass: 0.4, com: [0.125, 0.0, 0.0], inertia: [5.0e-5, 2.1e-3, 2.1e-3], child_offset: [0.25, 0.0, 0.0]}
    torque_sensor: {stiffness: 2000.0, damping: 2.0}
