# panda_realism_normal.yaml with a ramp fault on joint 4 from 40 s: its actuator drifts from the command by
# 0.02 Nm/s (rotor side), about a tenth of its gravity load per second
name: panda_realism_ramp_joint4
robot: ../robots/panda_realism.yaml
duration: 60.0
rate: 1000.0
seed: 0
noise: {velocity: 1.0e-3, torque: 2.0e-2}
trajectories:
  1: {amplitudes: [0.4, 0.15], frequencies: [0.9, 2.3], phases: [0.0, 1.0]}
  2: {amplitudes: [0.3, 0.1], frequencies: [0.7, 2.9], phases: [0.5, 2.0], offset: 0.0}
  3: {amplitudes: [0.35, 0.1], frequencies: [1.1, 3.1], phases: [1.0, 0.3]}
  4: {amplitudes: [0.3, 0.1], frequencies: [0.8, 2.7], phases: [2.0, 1.5], offset: -1.5708}
  5: {amplitudes: [0.4, 0.12], frequencies: [1.3, 3.3], phases: [0.2, 2.4]}
  6: {amplitudes: [0.3, 0.1], frequencies: [1.0, 2.5], phases: [1.5, 0.7], offset: 1.5708}
  7: {amplitudes: [0.4, 0.15], frequencies: [1.2, 3.7], phases: [0.9, 0.1]}
faults: [{module: 4, kind: ramp, onset: 40.0, rate: 0.02}]
