# Shipped for paper_two_link by scripts/ship_detectors.sh: the best per-module detector on its held-out runs
# (meets the target of no false alarm and no missed fault above the smallest detectable step; ranking:
# bounded, adaptive, paper, fixed_model, acceleration).
# Candidate 'bounded' of study 'default' (seed 2026): eq (30)-(31): no adaptation, fixed threshold rho_c + sum |Y_f,j| 0.3 |theta_j| from the start.
# Calibrated by `mrr evaluate` on 12 fault-free runs of 40 s of paper_two_link (draw.json: paper_two_link/calibration/*), their own motions, payloads, model errors and noise.
# Held out, on 36 fault-free and 119 fault runs it did not see (1.96 h monitored):
#   false alarms: 0 (0.00 per hour); largest (|e| - b) / rho_c before any fault: 0.426
#   faults detected: 84.0 % of 119; missed above the smallest detectable step: 0 of 78; delay p50 / p95: 0.0621 s / 1.13 s
#   another module flagged too: 0.8 % of the fault runs
defaults:
  detector: bounded
  alpha: 1.0
  beta: 10.0
  Gamma: [3.5, 2.0, 2.25, 3.0]
  sigma0: 0.1
  M0: 150.0
  epsilon: 0.001
  threshold: fixed
  theta_hat0_scale: [1.0, 1.0, 1.0, 1.0]
  max_abs_input: 1000000.0
  uncertainty: 0.3
  derivative_cutoff: 100.0
  observer_gain: 10.0
modules:
  1: {t_c: 0.0, rho_c: 0.001001}
  2: {t_c: 0.0, rho_c: 0.001001}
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
  created: '2026-12-15T11:29:11Z'
  modules:
    1: {t_settle: 0.0, e_steady: 6.304884602660965e-05, e_after_tc: 0.0001377572792936063, e_max: 0.0001377572792936063,
      runs: 12, duration: 40.0}
    2: {t_settle: 0.0, e_steady: 0.00030467800404207474, e_after_tc: 0.00047572473428848805, e_max: 0.00047572473428848805,
      runs: 12, duration: 40.0}
  holdout_sources: [paper_two_link/fault_free/*, paper_two_link/fault/* (before the onset)]
  holdout:
    1: {runs: 156, false_alarms: 0, margin_used: 0.4263143501946667}
    2: {runs: 156, false_alarms: 0, margin_used: 0.3810110194541443}
