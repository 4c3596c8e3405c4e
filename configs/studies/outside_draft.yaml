# A draft of the study outside the model's class (issue 21): the plant's truth conditions of docs/realism.md,
# each a realism draw per module and run ({} is eq (4)-(6) itself, the in-class contrast), and their mix, on the
# three robots. Its counts are a timing draft, not the study: 2 calibration runs pooled over the conditions, no
# instances or commissioning yet. Measured on 2 cores (docs/evaluation.md, "Robot instances and commissioning"):
#   mrr evaluate --study configs/studies/outside_draft.yaml --fault-free-hours 0.47 --no-figures
# 2.17 simulated hours in 7.8 min (16.6x real time); the batch plant is 97 % of a Panda batch's time.
# For Table I's actuators the thermal `coulomb` coefficient stays near 0.002/K (the default study's header says why).
name: outside-draft
seed: 2027
rate: 1000.0
calibration_runs: 2
calibration_duration: 120.0
margin: 1.5
rho_floor: 0.001             # [Nm] every candidate's least rho_c: no detector gets a floor the others lack
fault_free_hours: 0.2
fault_free_duration: 120.0
fault_duration: 40.0
margins: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0, 5.0]

robots:
  paper_two_link:
    robot: robots/paper_two_link.yaml
    motion: {components: 3, frequency: {low: 0.8, high: 8.0}, max_velocity: 2.5, max_acceleration: 8.0}
    mismatch: {coulomb: 0.03, load: 0.03}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.5e-3, high: 2.0e-3}}
    fault_runs: 14
    conditions: &conditions
      in class: {}
      lugre: {friction: {model: lugre, presliding: {low: 1.0e-4, high: 1.0e-3}, stribeck_shape: {low: 0.5, high: 2.0}}}
      thermal: {thermal: {start: {low: -25.0, high: 0.0}, warm_up: {low: 120.0, high: 600.0}, coulomb: 0.002}}
      ripple: {ripple: {wave_generator: {low: 0.0, high: 0.2}, output: {low: 0.0, high: 0.1}}}
      actuator: {actuator: {torque_constant: {low: 0.9, high: 1.1}}}
      sensors: {torque_sensor: {gain: {low: 0.98, high: 1.02}, offset: {low: -0.002, high: 0.002}}, encoder: {counts: 16384}}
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
    mismatch: {coulomb: 0.03, load: 0.03}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.5e-3, high: 2.0e-3}}
    fault_runs: 14
    conditions: *conditions
  panda:
    robot: robots/panda.yaml
    motion: {components: 3, frequency: {low: 0.3, high: 4.0}, max_velocity: 1.0, max_acceleration: 4.0, range_fraction: 0.5}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.01, high: 0.05}}
    fault_runs: 14
    conditions: *conditions

faults:
  sizes:
    free_swing: [1.0]
    ramp: [0.1, 0.3, 1.0]
    saturation: [0.75, 0.5, 0.25]
    bias: [0.03, 0.1, 0.3, 1.0]
    gain_loss: [0.9, 0.7, 0.4]
  onset: {low: 30.0, high: 36.0}
  ending: 0.3
  lasting: {low: 0.5, high: 3.0}

candidates:
  paper: {description: "the paper's settings as published"}
  adaptive: {settings: {theta_hat0_scale: [1.0, 1.0, 1.0, 1.0]}}
  fixed_model: {settings: {detector: fixed_model, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], threshold: fixed}}
  bounded: {settings: {detector: bounded, theta_hat0_scale: [1.0, 1.0, 1.0, 1.0], uncertainty: 0.3, threshold: fixed}}
