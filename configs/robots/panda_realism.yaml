# The Franka Panda of panda.yaml (the same modules, friction and URDF: what the controllers and a detector know),
# simulated on a plant that is not its model (the realism block, docs/realism.md): LuGre friction with 0.5 mrad
# of presliding and a Stribeck exponent of 1, a slow 3 K drift over an hour, a harmonic drive's ripple, a 20 mNm
# torque-sensor offset, velocity from 2^14-count motor encoders. The README's commissioning example runs on it.
name: panda
urdf: panda.urdf
gravity: [0.0, 0.0, -9.81]
modules:
  - id: 1
    name: panda joint 1
    rotor_inertia: 6.05721e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.00273075, Fs: 0.000819225, Ftau: 100.0, g1: 0.0114943, g2: 0.0}
    joint_axis: [0, 0, 1]
    joint_range: [-2.8973, 2.8973]
    torque_limit: 0.87
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
  - id: 2
    name: panda joint 2
    rotor_inertia: 6.05721e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.0043612, Fs: 0.00130836, Ftau: 100.0, g1: 0.0114943, g2: 0.0}
    joint_axis: [0, 1, 0]
    joint_range: [-1.7628, 1.7628]
    torque_limit: 0.87
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
  - id: 3
    name: panda joint 3
    rotor_inertia: 4.62474e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.0032034, Fs: 0.00096102, Ftau: 100.0, g1: 0.0114943, g2: 0.0}
    joint_axis: [0, 0, 1]
    joint_range: [-2.8973, 2.8973]
    torque_limit: 0.87
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
  - id: 4
    name: panda joint 4
    rotor_inertia: 4.62474e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.006397, Fs: 0.0019191, Ftau: 100.0, g1: 0.0114943, g2: 0.0}
    joint_axis: [0, -1, 0]
    joint_range: [-3.0718, -0.0698]
    torque_limit: 0.87
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
  - id: 5
    name: panda joint 5
    rotor_inertia: 2.05544e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.0041952, Fs: 0.00125856, Ftau: 100.0, g1: 0.0833333, g2: 0.0}
    joint_axis: [0, 0, 1]
    joint_range: [-2.8973, 2.8973]
    torque_limit: 0.12
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
  - id: 6
    name: panda joint 6
    rotor_inertia: 2.05544e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.00151505, Fs: 0.000454515, Ftau: 100.0, g1: 0.0833333, g2: 0.0}
    joint_axis: [0, -1, 0]
    joint_range: [-0.0175, 3.7525]
    torque_limit: 0.12
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
  - id: 7
    name: panda joint 7
    rotor_inertia: 2.05544e-05
    gear_ratio: 100
    friction: {B: 0.001, Fc: 0.00282445, Fs: 0.000847335, Ftau: 100.0, g1: 0.0833333, g2: 0.0}
    joint_axis: [0, 0, -1]
    joint_range: [-2.8973, 2.8973]
    torque_limit: 0.12
    torque_sensor: {stiffness: 10000.0, damping: 10.0}
realism:
  friction: {model: lugre, presliding: 5.0e-4, stribeck_shape: 1.0}
  thermal: {drift: 3.0, drift_period: 3600.0}
  ripple: {wave_generator: 0.1, output: 0.05}
  torque_sensor: {offset: 0.02}
  encoder: {counts: 16384}
