# Eq (30)-(31)'s bounded detector on an identified robot file, before calibration.
# Its bound is 3 standard errors of each friction parameter, as `mrr identify` wrote them in the robot file's
# `identification` blocks, plus their structural term (the validation's 99.9th percentile of |e|); a parameter
# the identification refused keeps the flat 30 % of its value. No adaptation; the threshold is fixed, so
# `mrr calibrate --detector configs/detectors/bounded_identified.yaml ...` adds each module's rho_c.
defaults:
  detector: bounded
  alpha: 1.0                     # filter gain of eq (19) [1/s]
  beta: 10.0                     # filter pole of eq (19) [1/s]: the identification's residuals are in its units
  threshold: fixed               # eq (31)
  theta_hat0_scale: [1.0, 1.0, 1.0, 1.0]   # the identified friction itself
  uncertainty_sigmas: 3.0        # k standard errors per parameter
  uncertainty: 0.3               # for a parameter the identification refused
  epsilon: 1.0e-3
