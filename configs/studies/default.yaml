# The evaluation study of `mrr evaluate` (docs/evaluation.md): three robots, six detectors, one seed.
# Every number below is this project's own choice; the paper gives no study to copy. Fault sizes are
# relative to each module's tau_ref, the 95th percentile of its |tau_cmd| over the calibration runs.
# Model error: every factor of the plant's truth is drawn in 1 +- its spread (mrr_contract/study.py),
# 20 % for friction, 10 % for rotor inertia and link masses; but for Table I's actuators the Coulomb
# friction's growth with the load, Fc dg/dtau_s, is 7 times the load's own reaction 1/gamma: the drive
# locks itself while it brakes its load, and the closed loop stays sane only while the controller's
# feed-forward cancels that term to a few per cent. Their Fc, g1 and g2 are drawn within 3 %.
# This study is the in-class contrast: the plant's truth is eq (4)-(6) (sim_bus.truth's own code for it).
# A robot's `realism:` (each field a value or a {low, high} range, drawn per module and run) takes the plant
# out of the model's class (docs/realism.md); for Table I's actuators keep the thermal `coulomb` coefficient
# near 0.002/K (+-5 % over 25 K) for the reason above, the viscous one may take the full 0.016/K (+-50 %).
name: default
seed: 2026
rate: 1000.0                 # samples per second per module
calibration_runs: 12         # fault-free, per robot, drawn apart from the report's runs
calibration_duration: 40.0   # [s]
margin: 1.5                  # rho_c = 1.5 x the largest |e| after t_c in any calibration run
fault_free_hours: 1.2        # fault-free runs per robot in the report [h] (t_c of each run is not monitored)
fault_free_duration: 120.0   # [s] per fault-free run
fault_duration: 30.0         # [s] per fault run
margins: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0, 5.0]   # ROC: factors on rho_c

robots:
  paper_two_link:
    robot: robots/paper_two_link.yaml
    motion: {components: 3, frequency: {low: 0.8, high: 8.0}, max_velocity: 2.5, max_acceleration: 8.0}
    payload: {probability: 0.6, mass: {low: 0.05, high: 0.3}, modules: [2], com: [0.25, 0.0, 0.0]}
    mismatch: {coulomb: 0.03, load: 0.03}   # Table I's drive locks itself: see the note at the top
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.5e-3, high: 2.0e-3}}
    fault_runs: 120
  spatial_chain_gravity:
    robot: robots/spatial_chain_gravity.yaml
    motion: {components: 3, frequency: {low: 0.5, high: 6.0}, max_velocity: 1.5, max_acceleration: 10.0}
    payload: {probability: 0.6, mass: {low: 0.05, high: 0.3}, modules: [4], com: [0.06, 0.0, 0.0]}
    mismatch: {coulomb: 0.03, load: 0.03}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.5e-3, high: 2.0e-3}}
    fault_runs: 120
  panda:
    robot: robots/panda.yaml
    motion: {components: 3, frequency: {low: 0.3, high: 4.0}, max_velocity: 1.0, max_acceleration: 4.0,
             range_fraction: 0.5}
    payload: {probability: 0.6, mass: {low: 0.2, high: 2.0}, modules: [7], com: [0.0, 0.0, 0.107]}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.01, high: 0.05}}
    fault_runs: 120

faults:
  sizes:
    free_swing: [1.0]               # the output is 0
    ramp: [0.1, 0.3, 1.0]           # drift rate [tau_ref / s]
    saturation: [0.75, 0.5, 0.25]   # output clipped at this level [tau_ref]
    bias: [0.03, 0.1, 0.3, 1.0]     # the output lacks this much [tau_ref], sign drawn
    gain_loss: [0.9, 0.7, 0.4]      # the output is this fraction of the command
  onset: {low: 20.0, high: 26.0}    # [s]: in steady operation, after every t_c but one (docs/evaluation.md)
  ending: 0.3                       # share of faults that end
  lasting: {low: 0.5, high: 3.0}    # [s]

candidates:
  paper:
    description: "the paper's settings as published: adaptive, theta_hat(0) 30 % off the robot file"
  adaptive:
    description: "the paper's scheme started from the robot file's friction"
    settings: {theta_hat0_scale: [1.0, 1.0, 1.0, 1.0]}
  fixed_model:
    description: "the same filters with Gamma = 0, at the robot file's friction; nothing converges: fixed threshold"
    settings: {detector: fixed_model, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], threshold: fixed}
  bounded:
    description: "eq (30)-(31): no adaptation, fixed threshold rho_c + sum |Y_f,j| 0.3 |theta_j| from the start"
    settings: {detector: bounded, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], uncertainty: 0.3, threshold: fixed}
  acceleration:
    description: "eq (17) on the velocity differentiated and low-passed at 100 rad/s, filtered by f"
    settings: {detector: acceleration, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], threshold: fixed}
  momentum:
    description: "the chain's generalized momentum observer, K_O = 10/s: needs every module (offline only)"
    settings: {detector: momentum, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], observer_gain: 10.0, threshold: fixed}
