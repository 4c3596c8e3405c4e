# The paper's detector settings (Section IV), before calibration.
# `mrr calibrate --detector configs/detectors/paper_settings.yaml ...` adds each
# module's t_c and rho_c (eq 53); configs/detectors/paper.yaml is its output.
defaults:
  alpha: 1.0                     # filter gain of eq (19) [1/s]
  beta: 10.0                     # filter pole of eq (19) [1/s]
  Gamma: [3.5, 2.0, 2.25, 3.0]   # diag of the adaptive gain, eq (33)
  sigma0: 0.1                    # switching sigma-modification, eq (34)
  M0: 150.0                      # above |theta| (~100, dominated by Ftau), eq (34)
  epsilon: 1.0e-3                # dead-zone offset before t_c, eq (53) [Nm]
  threshold: dead_zone           # eq (53); `fixed` for eq (31)
  theta_hat0_scale: [1.3, 0.7, 1.3, 0.7]   # theta_hat(0) = theta x (1.3, 0.7, 1.3, 0.7): the paper's +-30 %
