"""The rows the compiled kernels work on (:mod:`module_agent._kernels`): which float holds what.

Apart from numba, so that :mod:`module_agent.compiled` reads and writes the rows without importing it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BATCH_COLUMNS",
    "BATCH_KEYS",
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
    "LANE_CONVERGING",
    "LANE_DUE",
    "LANE_FALLBACK",
    "LANE_FORM",
    "LANE_ROWS",
    "L_CONST",
    "L_STATE",
    "MONITOR_RECORD",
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
    "batch_bytes",
    "residual_view",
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

# a monitor's lane (module_agent.monitor): one (LANE_ROWS, C_LEN) array per module, its rows the constants and two
# state rows (the current one, and the next step's scratch: a refused sample leaves the current one as it was)
L_CONST, L_STATE = 0, 1
LANE_ROWS = 3

# the monitor's own fields while the lane holds them: one record (a numpy structured array of one element), read and
# written by name by the kernel and by Python alike, so that a new field is added here and where it is used
MONITOR_RECORD = np.dtype(
    [
        ("cur", np.int64),  # the current state row of the lane (1 or 2)
        ("seq", np.int64),  # the last accepted seq (-1: none)
        ("t", np.float64),  # the last accepted sample time [s] (NaN: none)
        ("accepted_since", np.int64),  # samples accepted since the last report
        ("missed_since", np.int64),  # seq numbers skipped since the last report
        ("missed", np.int64),  # seq numbers skipped, all told
        ("lag", np.float64),  # the largest lag since the last report [s] (NaN: none)
        ("ring_n", np.int64),  # ring rows written
        ("every", np.int64),  # residual_every
        ("window_n", np.int64),  # the residual window's samples so far
        ("peak", np.float64),  # its largest |e| (-1: none yet)
        ("dead_zone", np.bool_),  # whether the threshold is eq (53)'s dead zone
        ("t_c", np.float64),  # and its t_c [s]
        # the window's residual (every one when residual_every is 1), floats side by side (residual_view)
        ("best_t", np.float64),
        ("best_seq", np.float64),  # exact: the lane takes seqs below 2**53
        ("best_e", np.float64),
        ("best_threshold", np.float64),
        ("best_tau_f", np.float64),
        ("best_tau_f_hat", np.float64),
        ("best_theta", np.float64, (4,)),
        ("best_flag", np.float64),  # 1.0: flagged
        ("last_flag", np.bool_),  # the flag of the last residual sent (residual_every > 1) or batched
        # every residual batched (residual_batch > 1): the rows held in the lane's batch array, and the bytes of
        # the ResidualBatchMsg the last step encoded into its output buffer when one was due
        ("module", np.int64),
        ("batch_size", np.int64),  # 0: not batching
        ("batch_n", np.int64),
        ("out_n", np.int64),
        # a latched fault: the samples kept after its flag up to watch_until [s], how many; its flag episodes
        ("latched", np.bool_),
        ("watch_until", np.float64),
        ("since_n", np.int64),
        ("last_flag_t", np.float64),  # NaN: none
        ("episode_start", np.float64),
        ("longest_flag", np.float64),
    ]
)
# a batched residual's row in the lane's (residual_batch, BATCH_COLUMNS) array: the order of the best_* fields
BATCH_COLUMNS = 11
# the keys of a ResidualBatchMsg in the order mrr_contract.wire.encode_residual_batch writes them
BATCH_KEYS = ("module", "t", "seq", "e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat")


def batch_bytes(size: int) -> int:
    """The most bytes a ResidualBatchMsg of ``size`` residuals takes, as the lane encodes it [B]: per residual 6
    float64 (9 B each), its seq (up to 9 B), its flag (1 B) and theta_hat (an array of 4: 37 B); the map, keys,
    array headers and the module id besides."""
    return 101 * size + 128


# what a lane step says: the sample is the pure path's to handle (nothing changed), or taken, with these bits
LANE_FALLBACK = -1
LANE_FORM = -2  # the same, because the sample is not in the usual form (its decoding is the pure path's)
LANE_DUE = 1  # a residual is due: the record's best_* fields hold it (batching: the output buffer its batch)
LANE_CONVERGING = 2  # the detector is converging after this sample

# a residual row's detector outputs (RESIDUAL_COLUMNS after t and module), then eq (30)'s bound
OUT_COLUMNS = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_0", "theta_1", "theta_2", "theta_3", "bound")


def residual_view(record: NDArray[np.void]) -> NDArray[np.float64]:
    """The record's ``best_*`` fields as one row of 11 floats, in their order (t, seq, e, threshold, tau_f,
    tau_f_hat, theta_hat (4), flag): read with one ``tolist()`` for each residual sent, where reading the fields
    one by one costs 25 times as much."""
    fields = MONITOR_RECORD.fields
    assert fields is not None
    start = fields["best_t"][1]
    assert fields["best_flag"][1] == start + (BATCH_COLUMNS - 1) * 8  # side by side, as declared
    return np.ndarray((BATCH_COLUMNS,), dtype=np.float64, buffer=record, offset=start)
