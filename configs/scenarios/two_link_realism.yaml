# The paper's two-link arm on a plant that is not its model (sim_bus.truth, docs/realism.md): LuGre friction
# with presliding and a Stribeck exponent of 1, a cold start 25 K below the robot file's temperature warming
# up over 5 minutes (viscous friction x1.49 at t = 0; the Coulomb part, which Table I's load dependence makes
# the loop sensitive to, x1.05), a harmonic drive's ripple, a torque constant 5 % low, a torque sensor 2 %
# high with an offset, velocity from 2^14-count encoder differences, stamp jitter and 1 % of samples lost.
name: two_link_realism
robot: ../robots/paper_two_link.yaml
duration: 120.0       # [s]
rate: 1000.0
seed: 1
noise: {velocity: 1.0e-3, torque: 1.0e-3}   # the encoder replaces the velocity's Gaussian noise
controller: {kp: 900.0, kd: 60.0, load_feedforward: 0.95}
plant:
  realism:
    friction: {model: lugre, presliding: 2.0e-4, stribeck_shape: 1.0}
    thermal: {start: -25.0, warm_up: 300.0, viscous: 0.016, coulomb: 0.002}
    ripple: {wave_generator: 0.2, output: 0.1, wave_generator_phase: 0.7}
    actuator: {torque_constant: 0.95}
    torque_sensor: {gain: 1.02, offset: 0.002, drift: 0.01}
    encoder: {counts: 16384}
    timing: {jitter: 2.0e-5, drop: 0.01}
