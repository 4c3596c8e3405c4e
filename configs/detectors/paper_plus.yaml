# The paper's calibrated settings (paper.yaml) for the hot-pluggable chain of
# robots/paper_two_link_plus.yaml. Module 3 carries joint 2's actuator and takes module 2's
# calibrated t_c and rho_c: it was not calibrated on its own (its link is lighter).
# Copied from paper.yaml by hand; regenerate when paper.yaml changes.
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
  3: {t_c: 21.98, rho_c: 0.003351}
