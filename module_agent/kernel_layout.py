"""The rows the compiled kernels work on (:mod:`module_agent._kernels`): which float holds what.

Apart from numba, so that :mod:`module_agent.compiled` reads and writes the rows without importing it.
"""

from __future__ import annotations

__all__ = [
    "C_ADAPT",
    "C_ALPHA",
    "C_B0",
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
    "H_ACC",
    "H_BEST",
    "H_CUR",
    "H_DEAD_ZONE",
    "H_EVERY",
    "H_LAG",
    "H_MISSED",
    "H_MISSED_SINCE",
    "H_PEAK",
    "H_RING_N",
    "H_SEQ",
    "H_T",
    "H_TC",
    "H_WIN_N",
    "LANE_CONVERGING",
    "LANE_DUE",
    "LANE_FALLBACK",
    "LANE_FORM",
    "LANE_ROWS",
    "L_CONST",
    "L_HOT",
    "L_STATE",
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
C_B0 = 61  # eq (30)'s structural term [Nm]
C_LEN = 62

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

# a monitor's lane (module_agent.monitor): one (LANE_ROWS, C_LEN) array per module, its rows the constants, two
# state rows (the current one, and the next step's scratch: a refused sample leaves the current one as it was) and
# the monitor's own fields
L_CONST, L_STATE, L_HOT = 0, 1, 3
LANE_ROWS = 4
# in the hot row: the current state row (1 or 2), last seq (-1: none), last t (NaN: none), samples accepted and
# seq numbers skipped since the last report, all skipped, the largest lag since the last report (NaN: none),
# ring rows written, residual_every, the residual window's samples and largest |e|; whether the threshold is
# eq (53)'s dead zone, and its t_c
H_CUR, H_SEQ, H_T, H_ACC, H_MISSED_SINCE, H_MISSED, H_LAG, H_RING_N, H_EVERY, H_WIN_N, H_PEAK = range(11)
H_DEAD_ZONE, H_TC = 11, 12
# the window's residual (every one when residual_every is 1): t, seq, e, threshold, tau_f, tau_f_hat, theta_hat
H_BEST = 13  # to H_BEST + 9
# what a lane step says: the sample is the pure path's to handle (nothing changed), or taken, with these bits
LANE_FALLBACK = -1
LANE_FORM = -2  # the same, because the sample is not in the usual form (its decoding is the pure path's)
LANE_DUE = 1  # a residual is due: H_BEST holds it
LANE_CONVERGING = 2  # the detector is converging after this sample

# a residual row's detector outputs (RESIDUAL_COLUMNS after t and module), then eq (30)'s bound
OUT_COLUMNS = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_0", "theta_1", "theta_2", "theta_3", "bound")
