# The paper's two-link MRR robot (Table I). Units: SI, joint space.
# friction: B [Nm s/rad], Fc, Fs [Nm], Ftau [s^2/rad^2] (Table I prints "Nm"; in
# eq (4) it multiplies qd^2), g1 [1/Nm], g2 [1/Nm^2].
# Both joints turn about parallel vertical axes: the arm moves in a horizontal plane,
# gravity does no work, and the light links keep joint torques in the range the
# paper's friction model implies (see paper_two_link_vertical.yaml for the other case).
# link / torque_sensor / torque_limit are for the simulated plant (sim_bus); Table I does not give them.
# torque_limit [Nm, rotor side]: six times the largest command of the paper's fault-free motion (0.35 Nm);
# no actuator of the paper's runs delivers more than 0.93 Nm, and a long fault that ends no longer drives
# the plant beyond any bound.
name: paper_two_link
modules:
  - id: 1
    name: base joint
    rotor_inertia: 1.68e-5   # I_m [kg m^2]
    gear_ratio: 101          # gamma [-]
    friction: {B: 0.12, Fc: 0.015, Fs: 0.0152, Ftau: 100.0, g1: 4.9, g2: 0.6}
    joint_axis: [0.0, 0.0, 1.0]
    link: {mass: 0.6, com: [0.15, 0.0, 0.0], inertia: [1.0e-4, 4.5e-3, 4.5e-3], child_offset: [0.3, 0.0, 0.0]}
    torque_sensor: {stiffness: 2000.0, damping: 2.0}   # [Nm/rad], [Nm s/rad]
    torque_limit: 2.0
  - id: 2
    name: elbow joint
    rotor_inertia: 1.68e-5
    gear_ratio: 101
    friction: {B: 0.1, Fc: 0.0124, Fs: 0.0143, Ftau: 90.0, g1: 5.2, g2: 0.8}
    joint_axis: [0.0, 0.0, 1.0]
    link: {mass: 0.4, com: [0.125, 0.0, 0.0], inertia: [5.0e-5, 2.1e-3, 2.1e-3], child_offset: [0.25, 0.0, 0.0]}
    torque_sensor: {stiffness: 2000.0, damping: 2.0}
    torque_limit: 2.0
# as a ROS 2 arm names its joints (mrr agent --source ros2, rosbag2 logs; README, "Monitoring a ROS 2 robot"):
# JointState on /joint_states (effort: the link-side torque sensor), link-side commands on a
# forward_command_controller's ~/commands
ros2:
  joint_states: /joint_states
  commands: {topic: /effort_controller/commands, type: Float64MultiArray, joints: [shoulder, elbow]}
  joints: {1: shoulder, 2: elbow}
  tau_s_side: link
  tau_cmd_side: link
