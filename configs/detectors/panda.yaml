# Shipped for panda by scripts/ship_detectors.sh: the best per-module detector on its held-out runs
# (meets the target of no false alarm and no missed fault above the smallest detectable step; ranking:
# bounded, adaptive, paper, acceleration, fixed_model).
# Candidate 'bounded' of study 'default' (seed 2026): eq (30)-(31): no adaptation, fixed threshold rho_c + sum |Y_f,j| 0.3 |theta_j| from the start.
# Calibrated by `mrr evaluate` on 12 fault-free runs of 40 s of panda (draw.json: panda/calibration/*), their own motions, payloads, model errors and noise.
# Held out, on 36 fault-free and 112 fault runs it did not see (1.97 h monitored):
#   false alarms: 0 (0.00 per hour); largest (|e| - b) / rho_c before any fault: 0.821
#   faults detected: 77.7 % of 112; missed above the smallest detectable step: 0 of 68; delay p50 / p95: 0.0907 s / 2.18 s
#   another module flagged too: 1.8 % of the fault runs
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
  3: {t_c: 0.0, rho_c: 0.001001}
  4: {t_c: 0.0, rho_c: 0.001001}
  5: {t_c: 0.0, rho_c: 0.001001}
  6: {t_c: 0.0, rho_c: 0.001001}
  7: {t_c: 0.0, rho_c: 0.001001}
calibration:
  method: fault-free runs; e_steady = max |e| over the last steady_fraction of each run; t_settle = first
    time after which |e| <= settle_factor * e_steady; t_c = time_margin * max t_settle (0 for a fixed
    threshold); rho_c = margin * max (|e| - b) after t_c, b the threshold's computed part (eq (30)'s bound,
    else 0)
  margin: 1.5
  time_margin: 1.2
  steady_fraction: 0.25
  settle_factor: 2.0
  sources: [panda/calibration/0000, panda/calibration/0001, panda/calibration/0002, panda/calibration/0003,
    panda/calibration/0004, panda/calibration/0005, panda/calibration/0006, panda/calibration/0007, panda/calibration/0008,
    panda/calibration/0009, panda/calibration/0010, panda/calibration/0011]
  created: '2026-12-15T11:30:00Z'
  modules:
    1: {t_settle: 0.0, e_steady: 0.00017298351131551495, e_after_tc: 0.00018784126665269724, e_max: 0.00018784126665269724,
      runs: 12, duration: 40.0}
    2: {t_settle: 0.0, e_steady: 0.00012067755755501887, e_after_tc: 0.0001268989612504085, e_max: 0.0001268989612504085,
      runs: 12, duration: 40.0}
    3: {t_settle: 0.0, e_steady: 9.47976522720178e-05, e_after_tc: 9.47976522720178e-05, e_max: 9.47976522720178e-05,
      runs: 12, duration: 40.0}
    4: {t_settle: 0.0, e_steady: 0.0001641780627799925, e_after_tc: 0.00019217742999565673, e_max: 0.00019217742999565673,
      runs: 12, duration: 40.0}
    5: {t_settle: 0.0, e_steady: 0.0001150438525916877, e_after_tc: 0.0001150438525916877, e_max: 0.0001150438525916877,
      runs: 12, duration: 40.0}
    6: {t_settle: 0.0, e_steady: 4.811934003369049e-05, e_after_tc: 5.2069426326502305e-05, e_max: 5.2069426326502305e-05,
      runs: 12, duration: 40.0}
    7: {t_settle: 0.0, e_steady: 5.458092526119683e-05, e_after_tc: 9.723843360361838e-05, e_max: 9.723843360361838e-05,
      runs: 12, duration: 40.0}
  holdout_sources: [panda/fault_free/*, panda/fault/* (before the onset)]
  holdout:
    1: {runs: 156, false_alarms: 0, margin_used: 0.2151675821372207}
    2: {runs: 156, false_alarms: 0, margin_used: 0.38355680611356796}
    3: {runs: 156, false_alarms: 0, margin_used: 0.15750572266525412}
    4: {runs: 156, false_alarms: 0, margin_used: 0.8213322367109943}
    5: {runs: 156, false_alarms: 0, margin_used: 0.5535739520693018}
    6: {runs: 156, false_alarms: 0, margin_used: 0.15077401142423213}
    7: {runs: 156, false_alarms: 0, margin_used: 0.19314405501278425}
