# The shipped detector of the paper's robot (paper_two_link.yaml) for the hot-pluggable chain of
# robots/paper_two_link_plus.yaml (what `mrr demo` runs). Module 3 carries joint 2's actuator and takes module
# 2's calibrated t_c and rho_c: it was not calibrated on its own (its link is lighter).
# Written by scripts/ship_detectors.sh from paper_two_link.yaml.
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
