# The study outside the model's class (issue 21; docs/evaluation.md, "Outside the model's class"): the plant's
# truth is not eq (4)-(6) but one of the truth models of docs/realism.md, drawn per module and robot instance, or
# their mix; the in-class contrast is configs/studies/default.yaml.
#
# Each robot has 2 instances per condition: an instance is one drawn truth (model error and truth models) shared by
# all its runs. Its user has the shipped robot file and the robot: the detectors know the file `mrr identify`
# gives from the instance's own excitation run (`mrr excite`'s design, 120 s, validated on a second run), they are
# calibrated on the instance's own fault-free runs (long enough for the adaptive estimate to settle), and the report
# runs are others again. Every candidate gets the same least rho_c (rho_floor): no detector has a floor the others
# lack. Onsets at 45-51 s: after the fixed detectors' t_c (0) and most adaptive modules'; the adaptive scheme's t_c
# reached 160 s on these 180 s calibration runs, and a fault before its module's t_c is counted apart.
#
# Size: 2 h fault-free per robot and condition (10 h per robot), 70 runs with one fault and 70 with two per robot.
# 93 min for the six candidates on this project's 2-core machine, shared with other jobs for part of it (57 min for
# four, in two parts; docs/evaluation.md, "Outside the model's class"); `--quick` draws a twentieth of it (9 min).
#   mrr evaluate --study configs/studies/outside.yaml --out out/outside
# For Table I's actuators the thermal `coulomb` coefficient stays near 0.002/K (the default study's header says why).
name: outside
seed: 2027
rate: 1000.0
calibration_runs: 2            # per instance
calibration_duration: 180.0    # [s]
margin: 1.5
rho_floor: 0.001               # [Nm] every candidate's least rho_c
fault_free_hours: 10.0         # per robot: 2 h per condition
fault_free_duration: 120.0
fault_duration: 70.0
margins: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0, 5.0]

robots:
  paper_two_link:
    robot: robots/paper_two_link.yaml
    motion: {components: 3, frequency: {low: 0.8, high: 8.0}, max_velocity: 2.5, max_acceleration: 8.0}
    payload: {probability: 0.6, mass: {low: 0.05, high: 0.3}, modules: [2], com: [0.25, 0.0, 0.0]}
    mismatch: {coulomb: 0.03, load: 0.03}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.5e-3, high: 2.0e-3}}
    fault_runs: 70
    two_fault_runs: 70
    instances: 2
    commissioning: {duration: 120.0}
    conditions: &conditions
      lugre: {friction: {model: lugre, presliding: {low: 1.0e-4, high: 1.0e-3}, stribeck_shape: {low: 0.5, high: 2.0}}}
      thermal: {thermal: {start: {low: -25.0, high: 0.0}, warm_up: {low: 120.0, high: 600.0}, coulomb: 0.002}}
      ripple: {ripple: {wave_generator: {low: 0.0, high: 0.2}, output: {low: 0.0, high: 0.1}}}
      drive:
        actuator: {torque_constant: {low: 0.9, high: 1.1}}
        torque_sensor: {gain: {low: 0.98, high: 1.02}, offset: {low: -0.002, high: 0.002}}
        encoder: {counts: 16384}
      mix:
        friction: {model: lugre, presliding: {low: 1.0e-4, high: 1.0e-3}, stribeck_shape: {low: 0.5, high: 2.0}}
        thermal: {start: {low: -25.0, high: 0.0}, warm_up: {low: 120.0, high: 600.0}, coulomb: 0.002}
        ripple: {wave_generator: {low: 0.0, high: 0.2}, output: {low: 0.0, high: 0.1}}
        actuator: {torque_constant: {low: 0.9, high: 1.1}}
        torque_sensor: {gain: {low: 0.98, high: 1.02}, offset: {low: -0.002, high: 0.002}}
        encoder: {counts: 16384}
  spatial_chain_gravity:
    robot: robots/spatial_chain_gravity.yaml
    motion: {components: 3, frequency: {low: 0.5, high: 6.0}, max_velocity: 1.5, max_acceleration: 10.0}
    payload: {probability: 0.6, mass: {low: 0.05, high: 0.3}, modules: [4], com: [0.06, 0.0, 0.0]}
    mismatch: {coulomb: 0.03, load: 0.03}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.5e-3, high: 2.0e-3}}
    fault_runs: 70
    two_fault_runs: 70
    instances: 2
    commissioning: {duration: 120.0}
    conditions: *conditions
  panda:
    robot: robots/panda.yaml
    motion: {components: 3, frequency: {low: 0.3, high: 4.0}, max_velocity: 1.0, max_acceleration: 4.0,
             range_fraction: 0.5}
    payload: {probability: 0.6, mass: {low: 0.2, high: 2.0}, modules: [7], com: [0.0, 0.0, 0.107]}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.01, high: 0.05}}
    fault_runs: 70
    two_fault_runs: 70
    instances: 2
    commissioning: {duration: 120.0}
    conditions: *conditions

faults:
  sizes:
    free_swing: [1.0]
    ramp: [0.1, 0.3, 1.0]
    saturation: [0.75, 0.5, 0.25]
    bias: [0.03, 0.1, 0.3, 1.0]
    gain_loss: [0.9, 0.7, 0.4]
  onset: {low: 45.0, high: 51.0}  # [s]: after every t_c
  ending: 0.3
  lasting: {low: 0.5, high: 3.0}

candidates:
  paper: {description: "the paper's settings as published"}
  adaptive: {settings: {theta_hat0_scale: [1.0, 1.0, 1.0, 1.0]}}
  fixed_model: {settings: {detector: fixed_model, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], threshold: fixed}}
  bounded: {settings: {detector: bounded, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], uncertainty: 0.3, threshold: fixed}}
  # issue 21, item 3: the same two detectors with rho_c from a tail model of the calibration runs (a Gumbel law on
  # their 1-s maxima, one passing per 1000 h of a module's monitoring) instead of 1.5 x their maximum
  fixed_model_tail:
    settings: {detector: fixed_model, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], threshold: fixed}
    tail_hours: 1000.0
  bounded_tail:
    settings: {detector: bounded, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], uncertainty: 0.3, threshold: fixed}
    tail_hours: 1000.0
