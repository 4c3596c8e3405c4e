# Section IV: free-swinging actuator: its output torque is 0, on joint 2 from t = 29 s.
# The run ends at 30.5 s, as the paper's figures do (their right column shows the last 1.5 s).
name: free_swing_joint2
robot: ../robots/paper_two_link.yaml
duration: 30.5        # [s]
rate: 1000.0          # samples per second per module
substeps: 4           # integration sub-steps per sample (torque sensor spring, friction)
seed: 2
noise: {velocity: 1.0e-3, torque: 1.0e-3}   # std [rad/s], [Nm]
controller: {kp: 900.0, kd: 60.0}           # [1/s^2], [1/s]: omega_n = 30 rad/s, critically damped
trajectories:
  1: {amplitudes: [0.8, 0.3, 0.1], frequencies: [1.3, 3.1, 7.0], phases: [0.0, 1.0, 2.0]}
  2: {amplitudes: [0.7, 0.35, 0.08], frequencies: [1.7, 3.7, 8.3], phases: [0.5, 2.2, 0.3]}
faults:
  - {module: 2, kind: free_swing, onset: 29.0}
