# The paper's settings (paper_settings.yaml, theta_hat(0) at +-30 %) calibrated by the study; shipped by
# scripts/ship_detectors.sh. `mrr reproduce` runs it; the default detector is paper_two_link.yaml.
# Candidate 'paper' of study 'default' (seed 2026): the paper's settings as published: adaptive, theta_hat(0) 30 % off the robot file.
# Calibrated by `mrr evaluate` on 12 fault-free runs of 40 s of paper_two_link (draw.json: paper_two_link/calibration/*), their own motions, payloads, model errors and noise.
# Held out, on 36 fault-free and 119 fault runs it did not see (1.62 h monitored):
#   false alarms: 0 (0.00 per hour); largest (|e| - b) / rho_c before any fault: 0.752
#   faults detected: 68.9 % of 119; missed above the smallest detectable step: 0 of 55; delay p50 / p95: 0.143 s / 5.21 s
#   another module flagged too: 5.9 % of the fault runs
defaults:
  detector: adaptive
  alpha: 1.0
  beta: 10.0
  Gamma: [3.5, 2.0, 2.25, 3.0]
  sigma0: 0.1
  M0: 150.0
  epsilon: 0.001
  threshold: dead_zone
  theta_hat0_scale: [1.3, 0.7, 1.3, 0.7]
  max_abs_input: 1000000.0
  uncertainty: 0.3
  derivative_cutoff: 100.0
  observer_gain: 10.0
modules:
  1: {t_c: 0.6877, rho_c: 0.01471}
  2: {t_c: 7.808, rho_c: 0.008089}
calibration:
  method: fault-free runs; e_steady = max |e| over the last steady_fraction of each run; t_settle = first
    time after which |e| <= settle_factor * e_steady; t_c = time_margin * max t_settle (0 for a fixed
    threshold); rho_c = margin * max (|e| - b) after t_c, b the threshold's computed part (eq (30)'s bound,
    else 0)
  margin: 1.5
  time_margin: 1.2
  steady_fraction: 0.25
  settle_factor: 2.0
  sources: [paper_two_link/calibration/0000, paper_two_link/calibration/0001, paper_two_link/calibration/0002,
    paper_two_link/calibration/0003, paper_two_link/calibration/0004, paper_two_link/calibration/0005,
    paper_two_link/calibration/0006, paper_two_link/calibration/0007, paper_two_link/calibration/0008,
    paper_two_link/calibration/0009, paper_two_link/calibration/0010, paper_two_link/calibration/0011]
  created: '2026-12-15T11:29:05Z'
  modules:
    1: {t_settle: 0.5730000000000001, e_steady: 0.004913338958769019, e_after_tc: 0.009805673788688404,
      e_max: 0.01090017726574304, runs: 12, duration: 40.0}
    2: {t_settle: 6.506, e_steady: 0.002858100257877914, e_after_tc: 0.0053926216370276964, e_max: 0.005752248861513683,
      runs: 12, duration: 40.0}
  holdout_sources: [paper_two_link/fault_free/*, paper_two_link/fault/* (before the onset)]
  holdout:
    1: {runs: 156, false_alarms: 0, margin_used: 0.7125656901486284}
    2: {runs: 156, false_alarms: 0, margin_used: 0.7520661685472975}
