"""The rows the compiled kernels work on (:mod:`module_agent._kernels`): which float holds what.

Apart from numba, so that :mod:`module_agent.compiled` reads and writes the rows without importing it.
"""

from __future__ import annotations

__all__ = [
    "C_ADAPT",
    "C_ALPHA",
    "C_BETA",
    "C_BOUNDED",
    "C_EPS",
    "C_G",
    "C_G1",
    "C_G2",
    "C_GD",
    "C_GDIAG",
    "C_IG",
    "C_LAM",
    "C_LEN",
    "C_LIM",
    "C_M",
    "C_M0",
    "C_MA",
    "C_MB",
    "C_RHOC",
    "C_SIG0",
    "C_UNTIL",
    "C_V",
    "C_W",
    "NONFINITE",
    "OK",
    "ORDER",
    "OUT_COLUMNS",
    "RANGE",
    "STATE",
    "S_BOUND",
    "S_COEF",
    "S_D",
    "S_E",
    "S_FAULT",
    "S_HC",
    "S_KF",
    "S_LEN",
    "S_N",
    "S_SIG",
    "S_T0",
    "S_TAUF",
    "S_TEL",
    "S_TFH",
    "S_TH",
    "S_THR",
    "S_TPREV",
    "S_U",
    "S_YF",
]

# constants of one detector
C_M, C_MA, C_MB, C_IG, C_G1, C_G2, C_ALPHA, C_BETA, C_SIG0, C_M0 = range(10)
C_EPS, C_UNTIL, C_RHOC, C_ADAPT, C_BOUNDED, C_LIM, C_GDIAG = range(10, 17)
C_G = 17  # Gamma, 16 row-major
C_GD = 33  # diag(Gamma), 4
C_LAM = 37  # eigenvalues of Gamma, 4
C_V = 41  # eigenvectors, 16 row-major: V[i][j] at 41 + 4 i + j
C_W = 57  # eq (30)'s bound weights, 4
C_LEN = 61

# state of one detector
S_TH = 0  # theta_hat, 4
S_T0, S_TPREV, S_N, S_TAUF, S_D = 4, 5, 6, 7, 8
S_YF = 9  # Y_f, 4
S_KF = 13
S_U = 14  # previous filter inputs (tau, qd, Y1, Psi, Y3, k), 6
S_HC = 20
S_COEF = 21  # (a, b_prev, b_new), 3
S_E, S_THR, S_BOUND, S_SIG, S_TFH, S_TEL, S_FAULT = 24, 25, 26, 27, 28, 29, 30
S_LEN = 31

# what a kernel says of a sample: taken, or why not (the pure form then raises the exact error)
OK, NONFINITE, RANGE, ORDER, STATE = 0, 1, 2, 3, 4

# a residual row's detector outputs (RESIDUAL_COLUMNS after t and module), then eq (30)'s bound
OUT_COLUMNS = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_0", "theta_1", "theta_2", "theta_3", "bound")
