# Shipped for spatial_chain_gravity by scripts/ship_detectors.sh: the best per-module detector on its held-out runs
# (meets the target of no false alarm and no missed fault above the smallest detectable step; ranking:
# acceleration, paper, fixed_model, adaptive, bounded).
# Candidate 'acceleration' of study 'default' (seed 2026): eq (17) on the velocity differentiated and low-passed at 100 rad/s, filtered by f.
# Calibrated by `mrr evaluate` on 12 fault-free runs of 40 s of spatial_chain_gravity (draw.json: spatial_chain_gravity/calibration/*), their own motions, payloads, model errors and noise.
# Held out, on 36 fault-free and 117 fault runs it did not see (1.97 h monitored):
#   false alarms: 0 (0.00 per hour); largest (|e| - b) / rho_c before any fault: 0.788
#   faults detected: 70.1 % of 117; missed above the smallest detectable step: 0 of 57; delay p50 / p95: 0.124 s / 3.21 s
#   another module flagged too: 0.0 % of the fault runs
defaults:
  detector: acceleration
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
  1: {t_c: 0.0, rho_c: 0.004344}
  2: {t_c: 0.0, rho_c: 0.03406}
  3: {t_c: 0.0, rho_c: 0.00366}
  4: {t_c: 0.0, rho_c: 0.004137}
calibration:
  method: fault-free runs; e_steady = max |e| over the last steady_fraction of each run; t_settle = first
    time after which |e| <= settle_factor * e_steady; t_c = time_margin * max t_settle (0 for a fixed
    threshold); rho_c = margin * max (|e| - b) after t_c, b the threshold's computed part (eq (30)'s bound,
    else 0)
  margin: 1.5
  time_margin: 1.2
  steady_fraction: 0.25
  settle_factor: 2.0
  sources: [spatial_chain_gravity/calibration/0000, spatial_chain_gravity/calibration/0001, spatial_chain_gravity/calibration/0002,
    spatial_chain_gravity/calibration/0003, spatial_chain_gravity/calibration/0004, spatial_chain_gravity/calibration/0005,
    spatial_chain_gravity/calibration/0006, spatial_chain_gravity/calibration/0007, spatial_chain_gravity/calibration/0008,
    spatial_chain_gravity/calibration/0009, spatial_chain_gravity/calibration/0010, spatial_chain_gravity/calibration/0011]
  created: '2026-12-15T11:29:30Z'
  modules:
    1: {t_settle: 0.0, e_steady: 0.0028953509104515745, e_after_tc: 0.0028953509104515745, e_max: 0.0028953509104515745,
      runs: 12, duration: 40.0}
    2: {t_settle: 0.0, e_steady: 0.020656299167240568, e_after_tc: 0.022701850283867304, e_max: 0.022701850283867304,
      runs: 12, duration: 40.0}
    3: {t_settle: 0.0, e_steady: 0.0021415217123646945, e_after_tc: 0.0024397643880241906, e_max: 0.0024397643880241906,
      runs: 12, duration: 40.0}
    4: {t_settle: 0.0, e_steady: 0.002718164788271037, e_after_tc: 0.0027579348708554148, e_max: 0.0027579348708554148,
      runs: 12, duration: 40.0}
  holdout_sources: [spatial_chain_gravity/fault_free/*, spatial_chain_gravity/fault/* (before the onset)]
  holdout:
    1: {runs: 156, false_alarms: 0, margin_used: 0.788385530669877}
    2: {runs: 156, false_alarms: 0, margin_used: 0.15107930582609028}
    3: {runs: 156, false_alarms: 0, margin_used: 0.7858285187102582}
    4: {runs: 156, false_alarms: 0, margin_used: 0.6750940784347531}
