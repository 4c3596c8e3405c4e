# The design draw of issue 21 (docs/evaluation.md, "Outside the model's class"): outside.yaml's robots, conditions
# and faults with another seed, one instance per condition, few fault-free hours and more two-fault runs. The
# constants set on it (the onset interval's deviance bound, module_agent.core.diagnosis.ONSET_SUPPORT; the
# attribution rule's onset condition) were chosen on its runs, which the report's draw (seed 2027) never holds:
#   mrr evaluate --study configs/studies/outside_design.yaml --out out/design          # 31 min on 2 cores
#   python scripts/design_onset_support.py out/design configs/studies/outside_design.yaml \
#       --robots paper_two_link --detectors fixed_model,adaptive --bounds 3.84,15,30,50,80
#   python scripts/design_attribution.py out/design/onset_support_paper_two_link_50.json
name: outside-design
seed: 2028
rate: 1000.0
calibration_runs: 2            # per instance
calibration_duration: 180.0    # [s]
margin: 1.5
rho_floor: 0.001               # [Nm] every candidate's least rho_c
fault_free_hours: 0.5           # per robot: a calibration and a glance, the report is outside.yaml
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
    fault_runs: 15
    two_fault_runs: 40
    instances: 1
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
    fault_runs: 15
    two_fault_runs: 40
    instances: 1
    commissioning: {duration: 120.0}
    conditions: *conditions
  panda:
    robot: robots/panda.yaml
    motion: {components: 3, frequency: {low: 0.3, high: 4.0}, max_velocity: 1.0, max_acceleration: 4.0,
             range_fraction: 0.5}
    payload: {probability: 0.6, mass: {low: 0.2, high: 2.0}, modules: [7], com: [0.0, 0.0, 0.107]}
    noise: {velocity: {low: 0.5e-3, high: 2.0e-3}, torque: {low: 0.01, high: 0.05}}
    fault_runs: 15
    two_fault_runs: 40
    instances: 1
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
