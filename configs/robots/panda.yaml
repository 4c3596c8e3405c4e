# The Franka Emika Panda's arm as a chain of seven joint modules with torque sensing, gravity on.
# Kinematics and link inertias: panda.urdf (Gaz, Cognetti, Oliva, Robuffo Giordano, De Luca, IEEE RA-L 2019,
# via MuJoCo Menagerie). The actuators are this project's own assumptions, built from published figures:
# - gear_ratio 100 for every joint (a harmonic drive; Franka does not publish its ratios);
# - rotor_inertia = the reflected inertia Franka gives for the FR3 (Drake's franka_description README:
#   0.6057 kg m^2 for axes 1-2, 0.4625 for 3-4, 0.2055 for 5-7) / gear_ratio^2;
# - friction, rotor side: Fc = phi1 / 2 / gear_ratio with phi1 the amplitude of Gaz et al.'s identified
#   sigmoid (0.546, 0.872, 0.641, 1.279, 0.839, 0.303, 0.565 Nm, joint side); B = 1e-3 Nm s/rad (0.1 at the
#   joint); Fs = 0.3 Fc, Ftau = 100 s^2/rad^2 as Table I's; load dependence g1 = 1 / rated torque (87 Nm for
#   joints 1-4, 12 Nm for 5-7: the Coulomb part doubles at the rated torque), g2 = 0;
# - torque_limit = the rated joint torque / gear_ratio; torque sensor 10 000 Nm/rad, 10 Nm s/rad.
# At home (q4 = -pi/2, q6 = pi/2) gravity loads joint 2 with 25 Nm and joint 4 with 19 Nm: g(tau_s) stays
# below 1.3, so no joint is locked by its friction (unlike Table I's actuators under gravity).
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
# As a ROS 2 robot (franka_ros2): joint_state_broadcaster's JointState (effort: the measured link-side torque
# tau_J) and an effort forward_command_controller's commands (link-side joint torques, divided by the gear ratio
# to the rotor side the model uses). What mrr agent --source ros2, mrr sim --ros2 and a rosbag2 log are read by.
ros2:
  domain_id: 0
  joint_states: /joint_states
  commands:
    topic: /effort_controller/commands
    type: Float64MultiArray
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
  joints: {1: panda_joint1, 2: panda_joint2, 3: panda_joint3, 4: panda_joint4, 5: panda_joint5, 6: panda_joint6, 7: panda_joint7}
  tau_s_side: link
  tau_cmd_side: link
  pair_tolerance: 0.002
  command_timeout: 0.05
