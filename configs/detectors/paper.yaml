# Detector settings calibrated by `mrr calibrate` from fault-free logs.
# Safety margin: rho_c = 1.5 x the largest |e| after t_c in any run; t_c = 1.2 x the latest settling time
# (settled: |e| stays below 2.0 x its level over the last 0.25 of the run).
# Command: mrr calibrate --quiet --samples fault_free_11.csv --samples fault_free_12.csv --samples fault_free_13.csv --detector configs/detectors/paper_settings.yaml --initial-scale 1.3,0.7,1.3,0.7 --initial-scale 0.7,1.3,0.7,1.3 --out configs/detectors/paper.yaml
defaults:
  alpha: 1.0
  beta: 10.0
  Gamma: [3.5, 2.0, 2.25, 3.0]
  sigma0: 0.1
  M0: 150.0
  epsilon: 0.001
  threshold: dead_zone
  theta_hat0_scale: [1.3, 0.7, 1.3, 0.7]
  max_abs_input: 1000000.0
modules:
  1: {t_c: 3.495, rho_c: 0.007498}
  2: {t_c: 21.98, rho_c: 0.003351}
calibration:
  method: fault-free runs; e_steady = max |e| over the last steady_fraction of each run; t_settle = first
    time after which |e| <= settle_factor * e_steady; t_c = time_margin * max t_settle; rho_c = margin
    * max |e| after t_c
  margin: 1.5
  time_margin: 1.2
  steady_fraction: 0.25
  settle_factor: 2.0
  sources: [fault_free_11.csv, fault_free_12.csv, fault_free_13.csv,
    'theta_hat0_scale=[1.3, 0.7, 1.3, 0.7]', 'theta_hat0_scale=[0.7, 1.3, 0.7, 1.3]']
  created: '2026-12-15T08:21:54Z'
  modules:
    1: {t_settle: 2.912, e_steady: 0.0032400539417070315, e_after_tc: 0.004998527685698133, e_max: 0.006734115814760352,
      runs: 6, duration: 60.0}
    2: {t_settle: 18.316, e_steady: 0.0015279142035945414, e_after_tc: 0.002233568748217056, e_max: 0.00690327383665959,
      runs: 6, duration: 60.0}
