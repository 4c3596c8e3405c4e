"""numba kernels of the detector (imported only by :mod:`module_agent.compiled`, when numba is installed).

:func:`step` is :meth:`FaultDetector.step <module_agent.core.detector.FaultDetector.step>` line for line, on a
state row of floats (the ``S_*`` indices) with a row of constants (``C_*``); the drivers step one
detector through a log or ``N`` detectors together. Compiled once per machine and cached by numba
beside this file (``__pycache__``).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from .core.diagnosis import FLAG_GAP
from .core.filters import _SERIES_BELOW, H_RTOL
from .core.friction import EXP_FLOOR
from .kernel_layout import (
    BATCH_KEYS,
    C_ADAPT,
    C_ALPHA,
    C_B0,
    C_BETA,
    C_BOUNDED,
    C_EPS,
    C_G,
    C_G1,
    C_G2,
    C_GD,
    C_GDIAG,
    C_IG,
    C_LAM,
    C_LIM,
    C_M,
    C_M0,
    C_MA,
    C_MB,
    C_RHOC,
    C_SIG0,
    C_UNTIL,
    C_V,
    C_W,
    L_CONST,
    LANE_CONVERGING,
    LANE_DUE,
    LANE_FALLBACK,
    LANE_FORM,
    MONITOR_RECORD,
    NONFINITE,
    OK,
    ORDER,
    RANGE,
    S_BOUND,
    S_COEF,
    S_D,
    S_E,
    S_FAULT,
    S_HC,
    S_KF,
    S_N,
    S_SIG,
    S_T0,
    S_TAUF,
    S_TEL,
    S_TFH,
    S_TH,
    S_THR,
    S_TPREV,
    S_U,
    S_YF,
    STATE,
)

__all__ = [
    "check", "decode_sample", "foh_recurrence", "lane_step", "model_velocity", "run_all", "run_one", "step",
    "step_all",
]  # fmt: skip

F64 = NDArray[np.float64]

# IEEE arithmetic as the pure form's (no fastmath: it would reorder sums and drop the finiteness checks)
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_inline = _jit
_pjit = numba.njit(cache=True, nogil=True, error_model="numpy", parallel=True)


@_inline
def check(c: F64, cj: int, s: F64, sj: int, t: float, qd: float, tau_s: float, tau_cmd: float) -> int:
    lim = c[cj, C_LIM]
    if (
        -lim <= qd <= lim
        and -lim <= tau_s <= lim
        and -lim <= tau_cmd <= lim
        and t > s[sj, S_TPREV]
        and math.isfinite(t)
    ):
        return OK
    if not (math.isfinite(t) and math.isfinite(qd) and math.isfinite(tau_s) and math.isfinite(tau_cmd)):
        return NONFINITE
    if not (-lim <= qd <= lim and -lim <= tau_s <= lim and -lim <= tau_cmd <= lim):
        return RANGE
    return ORDER


@_inline
def step(c: F64, cj: int, s: F64, sj: int, o: F64, oj: int, t: float, qd: float, tau_s: float, tau_cmd: float) -> int:
    """FaultDetector.step from state ``s[sj]`` into ``o[oj]`` (``s[sj]`` untouched); the sample is checked already.

    Rows by index, not views: a view per call costs reference counting, more than the arithmetic.
    """
    # what this step may leave as it was
    o[oj, S_T0] = s[sj, S_T0]
    o[oj, S_HC] = s[sj, S_HC]
    o[oj, S_COEF], o[oj, S_COEF + 1], o[oj, S_COEF + 2] = s[sj, S_COEF], s[sj, S_COEF + 1], s[sj, S_COEF + 2]
    alpha = c[cj, C_ALPHA]
    th0, th1, th2, th3 = s[sj, S_TH], s[sj, S_TH + 1], s[sj, S_TH + 2], s[sj, S_TH + 3]
    M = c[cj, C_M]
    # eq (5): sat(qd)
    sg = 1.0 if qd > 0.0 else (-1.0 if qd < 0.0 else 0.0)
    a_s = tau_s if tau_s >= 0.0 else -tau_s
    q2 = qd * qd
    ft = th3 if th3 > 0.0 else 0.0
    x = -ft * q2
    E = math.exp(x if x > EXP_FLOOR else EXP_FLOOR)
    # eq (11)
    Psi = E * sg
    Y1 = (1.0 + a_s * (c[cj, C_G1] + c[cj, C_G2] * a_s)) * sg
    Y3 = -th2 * q2 * Psi
    # eq (9), (32): tau_s/gamma + Phi sat(qd) = tau_s/gamma - Ftau_hat Y3
    k = tau_s * c[cj, C_IG] - ft * Y3
    n = s[sj, S_N]
    if n == 0.0:
        o[oj, S_TH], o[oj, S_TH + 1], o[oj, S_TH + 2], o[oj, S_TH + 3] = th0, th1, th2, th3
        o[oj, S_T0] = t
        o[oj, S_TAUF] = 0.0
        o[oj, S_KF] = 0.0
        o[oj, S_YF], o[oj, S_YF + 1], o[oj, S_YF + 2], o[oj, S_YF + 3] = 0.0, 0.0, 0.0, 0.0
        # eq (22)
        o[oj, S_D] = -alpha * qd * M
        o[oj, S_U], o[oj, S_U + 1], o[oj, S_U + 2], o[oj, S_U + 3], o[oj, S_U + 4], o[oj, S_U + 5] = (
            tau_cmd,
            qd,
            Y1,
            Psi,
            Y3,
            k,
        )
        o[oj, S_TPREV] = t
        o[oj, S_N] = 1.0
        o[oj, S_TEL] = 0.0
        o[oj, S_TFH] = 0.0
        o[oj, S_E] = 0.0
        o[oj, S_BOUND] = 0.0
        o[oj, S_THR] = c[cj, C_EPS] if c[cj, C_UNTIL] > -np.inf else c[cj, C_RHOC]
        o[oj, S_FAULT] = 0.0
        o[oj, S_SIG] = 0.0
        return OK
    h = t - s[sj, S_TPREV]
    # intervals equal to H_RTOL relative share coefficients
    if abs(h - s[sj, S_HC]) <= H_RTOL * h:
        a, bp, bn = s[sj, S_COEF], s[sj, S_COEF + 1], s[sj, S_COEF + 2]
    else:
        # filters.foh_coefficients
        xb = c[cj, C_BETA] * h
        a = math.exp(-xb)
        if xb < _SERIES_BELOW:
            c_prev = 0.5 - xb / 3.0 + xb * xb / 8.0 - xb * xb * xb / 30.0
            c_new = 0.5 - xb / 6.0 + xb * xb / 24.0 - xb * xb * xb / 120.0
        else:
            one_minus_a = -math.expm1(-xb)
            c_prev = (one_minus_a - xb * a) / (xb * xb)
            c_new = one_minus_a / xb - c_prev
        bp = alpha * h * c_prev
        bn = alpha * h * c_new
        o[oj, S_HC] = h
        o[oj, S_COEF], o[oj, S_COEF + 1], o[oj, S_COEF + 2] = a, bp, bn
    Yf0 = s[sj, S_YF]
    Yf1 = s[sj, S_YF + 1]
    Yf2 = s[sj, S_YF + 2]
    Yf3 = s[sj, S_YF + 3]
    # eq (18)
    tau_f = a * s[sj, S_TAUF] + bp * s[sj, S_U] + bn * tau_cmd
    # eq (22)
    d = a * s[sj, S_D]
    # eq (23)
    Yf0 = a * Yf0 + bp * s[sj, S_U + 1] + bn * qd
    Yf1 = a * Yf1 + bp * s[sj, S_U + 2] + bn * Y1
    Yf2 = a * Yf2 + bp * s[sj, S_U + 3] + bn * Psi
    Yf3 = a * Yf3 + bp * s[sj, S_U + 4] + bn * Y3
    # eq (32)
    k_f = a * s[sj, S_KF] + bp * s[sj, S_U + 5] + bn * k
    tau_f_hat = c[cj, C_MA] * qd - c[cj, C_MB] * Yf0 + d + (Yf0 * th0 + Yf1 * th1 + Yf2 * th2 + Yf3 * th3) + k_f
    # eq (25)
    e = tau_f - tau_f_hat
    abs_e = e if e >= 0.0 else -e
    t_el = t - s[sj, S_T0]
    # eq (30)
    if c[cj, C_BOUNDED] != 0.0:
        b = (
            c[cj, C_B0]
            + c[cj, C_W] * abs(Yf0)
            + c[cj, C_W + 1] * abs(Yf1)
            + c[cj, C_W + 2] * abs(Yf2)
            + c[cj, C_W + 3] * abs(Yf3)
        )
    else:
        b = 0.0
    # eq (53) / (31)
    thr = abs_e + c[cj, C_EPS] if t_el <= c[cj, C_UNTIL] else c[cj, C_RHOC] + b
    sig = 0.0
    if c[cj, C_ADAPT] != 0.0:
        # eq (34)
        norm = math.sqrt(th0 * th0 + th1 * th1 + th2 * th2 + th3 * th3)
        sig0 = c[cj, C_SIG0]
        sig = sig0 * (norm / c[cj, C_M0] - 1.0)
        sig = 0.0 if sig < 0.0 else (sig0 if sig > sig0 else sig)
        # eq (33), gradient part, linearly implicit
        if c[cj, C_GDIAG] != 0.0:
            GY0 = c[cj, C_GD] * Yf0
            GY1 = c[cj, C_GD + 1] * Yf1
            GY2 = c[cj, C_GD + 2] * Yf2
            GY3 = c[cj, C_GD + 3] * Yf3
        else:
            g = C_G
            GY0 = c[cj, g] * Yf0 + c[cj, g + 1] * Yf1 + c[cj, g + 2] * Yf2 + c[cj, g + 3] * Yf3
            GY1 = c[cj, g + 4] * Yf0 + c[cj, g + 5] * Yf1 + c[cj, g + 6] * Yf2 + c[cj, g + 7] * Yf3
            GY2 = c[cj, g + 8] * Yf0 + c[cj, g + 9] * Yf1 + c[cj, g + 10] * Yf2 + c[cj, g + 11] * Yf3
            GY3 = c[cj, g + 12] * Yf0 + c[cj, g + 13] * Yf1 + c[cj, g + 14] * Yf2 + c[cj, g + 15] * Yf3
        w = h * e / (1.0 + h * (Yf0 * GY0 + Yf1 * GY1 + Yf2 * GY2 + Yf3 * GY3))
        th0 += GY0 * w
        th1 += GY1 * w
        th2 += GY2 * w
        th3 += GY3 * w
        # eq (33), leakage part, implicit
        if sig > 0.0:
            hs = h * sig
            if c[cj, C_GDIAG] != 0.0:
                th0 /= 1.0 + hs * c[cj, C_GD]
                th1 /= 1.0 + hs * c[cj, C_GD + 1]
                th2 /= 1.0 + hs * c[cj, C_GD + 2]
                th3 /= 1.0 + hs * c[cj, C_GD + 3]
            else:
                # detector._leak_general: V diag(1 / (1 + hs lambda)) V^T theta
                v = C_V
                c0 = (c[cj, v] * th0 + c[cj, v + 4] * th1 + c[cj, v + 8] * th2 + c[cj, v + 12] * th3) / (
                    1.0 + hs * c[cj, C_LAM]
                )
                c1 = (c[cj, v + 1] * th0 + c[cj, v + 5] * th1 + c[cj, v + 9] * th2 + c[cj, v + 13] * th3) / (
                    1.0 + hs * c[cj, C_LAM + 1]
                )
                c2 = (c[cj, v + 2] * th0 + c[cj, v + 6] * th1 + c[cj, v + 10] * th2 + c[cj, v + 14] * th3) / (
                    1.0 + hs * c[cj, C_LAM + 2]
                )
                c3 = (c[cj, v + 3] * th0 + c[cj, v + 7] * th1 + c[cj, v + 11] * th2 + c[cj, v + 15] * th3) / (
                    1.0 + hs * c[cj, C_LAM + 3]
                )
                th0 = c[cj, v] * c0 + c[cj, v + 1] * c1 + c[cj, v + 2] * c2 + c[cj, v + 3] * c3
                th1 = c[cj, v + 4] * c0 + c[cj, v + 5] * c1 + c[cj, v + 6] * c2 + c[cj, v + 7] * c3
                th2 = c[cj, v + 8] * c0 + c[cj, v + 9] * c1 + c[cj, v + 10] * c2 + c[cj, v + 11] * c3
                th3 = c[cj, v + 12] * c0 + c[cj, v + 13] * c1 + c[cj, v + 14] * c2 + c[cj, v + 15] * c3
    if not (math.isfinite(e) and math.isfinite(th0 + th1 + th2 + th3)):
        return STATE
    o[oj, S_TAUF] = tau_f
    o[oj, S_D] = d
    o[oj, S_YF], o[oj, S_YF + 1], o[oj, S_YF + 2], o[oj, S_YF + 3] = Yf0, Yf1, Yf2, Yf3
    o[oj, S_KF] = k_f
    o[oj, S_TFH] = tau_f_hat
    o[oj, S_E] = e
    o[oj, S_BOUND] = b
    o[oj, S_THR] = thr
    o[oj, S_FAULT] = 1.0 if abs_e > thr else 0.0
    o[oj, S_SIG] = sig
    o[oj, S_TH], o[oj, S_TH + 1], o[oj, S_TH + 2], o[oj, S_TH + 3] = th0, th1, th2, th3
    o[oj, S_U], o[oj, S_U + 1], o[oj, S_U + 2], o[oj, S_U + 3], o[oj, S_U + 4], o[oj, S_U + 5] = (
        tau_cmd,
        qd,
        Y1,
        Psi,
        Y3,
        k,
    )
    o[oj, S_TPREV] = t
    o[oj, S_TEL] = t_el
    o[oj, S_N] = n + 1.0
    return OK


@_jit
def run_one(c: F64, s: F64, t: F64, qd: F64, tau_s: F64, tau_cmd: F64, out: F64, at: NDArray[np.int64]) -> int:
    """One detector (``c``, ``s`` of one row) over ``T`` samples; sample ``k``'s OUT_COLUMNS go to ``out[:, at[k]]``.

    Writing where the caller wants them (its log's rows, modules interleaved) saves a copy and a scatter of the
    whole table. Returns the samples taken; ``s`` holds the state after them.
    """
    ss = np.empty((2, s.shape[1]))
    ss[0] = s[0]
    r = 0
    taken = t.shape[0]
    for k in range(t.shape[0]):
        if check(c, 0, ss, r, t[k], qd[k], tau_s[k], tau_cmd[k]) != OK:
            taken = k
            break
        if step(c, 0, ss, r, ss, 1 - r, t[k], qd[k], tau_s[k], tau_cmd[k]) != OK:
            taken = k
            break
        r = 1 - r
        j = at[k]
        out[0, j] = ss[r, S_E]
        out[1, j] = ss[r, S_THR]
        out[2, j] = ss[r, S_FAULT]
        out[3, j] = ss[r, S_TAUF]
        out[4, j] = ss[r, S_TFH]
        out[5, j] = ss[r, S_TH]
        out[6, j] = ss[r, S_TH + 1]
        out[7, j] = ss[r, S_TH + 2]
        out[8, j] = ss[r, S_TH + 3]
        out[9, j] = ss[r, S_BOUND]
    s[0] = ss[r]
    return int(taken)


@_jit
def _refusal(status: NDArray[np.int64]) -> tuple[int, int]:
    """As the batch form: a non-finite value anywhere first, then a range, then an order, then a state refusal."""
    for want in (NONFINITE, RANGE, ORDER, STATE):
        for j in range(status.shape[0]):
            if status[j] == want:
                return want, j
    return OK, -1


@_pjit
def step_all(C: F64, S: F64, S_next: F64, t: F64, qd: F64, tau_s: F64, tau_cmd: F64) -> tuple[int, int]:
    """N detectors one sample each, from ``S`` into ``S_next``: ``(status, detector)`` of a refusal, or ``(0, -1)``."""
    n = C.shape[0]
    status = np.empty(n, dtype=np.int64)
    for j in numba.prange(n):
        status[j] = check(C, j, S, j, t[j], qd[j], tau_s[j], tau_cmd[j])
    found, j = _refusal(status)
    if found != OK:
        return found, j
    for j in numba.prange(n):
        status[j] = step(C, j, S, j, S_next, j, t[j], qd[j], tau_s[j], tau_cmd[j])
    return _refusal(status)


@_pjit
def _run_detectors(C: F64, S: F64, t: F64, qd: F64, tau_s: F64, tau_cmd: F64, keep: NDArray[np.int64], out: F64,
                   T: int, first: NDArray[np.int64], status: NDArray[np.int64]) -> None:  # fmt: skip
    """Each detector through its ``T`` first steps on its own (in parallel); ``first[j]`` its first refusal."""
    for j in numba.prange(C.shape[0]):
        ss = np.empty((2, S.shape[1]))
        ss[0] = S[j]
        r = 0
        first[j] = T
        status[j] = OK
        for k in range(T):
            why = check(C, j, ss, r, t[k, j], qd[k, j], tau_s[k, j], tau_cmd[k, j])
            if why == OK:
                why = step(C, j, ss, r, ss, 1 - r, t[k, j], qd[k, j], tau_s[k, j], tau_cmd[k, j])
            if why != OK:
                first[j] = k
                status[j] = why
                break
            r = 1 - r
            for i in range(keep.shape[0]):
                out[i, j, k] = ss[r, keep[i]]
        S[j] = ss[r]


@_jit
def run_all(C: F64, S: F64, t: F64, qd: F64, tau_s: F64, tau_cmd: F64, keep: NDArray[np.int64], out: F64
            ) -> tuple[int, int, int]:  # fmt: skip
    """N detectors over ``T`` steps; ``out`` (len(keep), N, T) gets the state entries ``keep`` after each step.

    Returns ``(steps taken, status, detector)``. As in the batch form a refused step changes no detector:
    ``S`` then holds every detector's state after the steps taken.
    """
    n, T = C.shape[0], t.shape[0]
    S0 = S.copy()
    first = np.empty(n, dtype=np.int64)
    status = np.empty(n, dtype=np.int64)
    _run_detectors(C, S, t, qd, tau_s, tau_cmd, keep, out, T, first, status)
    taken = first.min()
    if taken == T:
        return T, OK, -1
    # which refusal the batch form would report at that step, then every detector back to it
    at = np.where(first == taken, status, OK)
    found, j = _refusal(at)
    S[:] = S0
    _run_detectors(C, S, t, qd, tau_s, tau_cmd, keep, out, taken, first, status)
    return taken, found, j


# ---------------------------------------------------------------- a monitor's lane: one sample, end to end
# the largest seq the lane holds exactly in a float (2**53); beyond it the pure path takes the samples
_SEQ_EXACT = 9007199254740992


@_inline
def _float64_be(p: bytes, i: int) -> tuple[bool, float]:
    """The big-endian IEEE float64 at ``p[i:i+8]``: ``(finite, value)``, built exactly (no reinterpret cast)."""
    bits = 0
    for k in range(8):
        bits = (bits << 8) | p[i + k]
    exp = (bits >> 52) & 0x7FF
    man = bits & 0xFFFFFFFFFFFFF
    if exp == 0x7FF:
        return False, 0.0
    # a normal number: 1.man * 2**(exp - 1023); a subnormal: 0.man * 2**-1022
    v = math.ldexp(float(man | 0x10000000000000), exp - 1075) if exp else math.ldexp(float(man), -1074)
    return True, -v if bits >> 63 else v


@_jit
def decode_sample(p: bytes) -> tuple[bool, float, int, float, float, float, float]:
    """``(taken, t, seq, q, qd, tau_cmd, tau_s)`` of a sample in its usual form, else ``taken`` False.

    The usual form: a msgpack map of exactly the six keys (any order), each float a float64, ``seq`` a
    non-negative integer below 2**53, nothing after the map. Each sample this takes,
    :func:`mrr_contract.wire.decode_sample_fields` takes with the same values; anything else (ints for
    floats, float32, a key missing or extra, NaN, trailing bytes, not msgpack) is left to it.
    """
    n = len(p)
    t = q = qd = tau_cmd = tau_s = 0.0
    seq = 0
    if n < 1 or p[0] != 0x86:  # fixmap of 6
        return False, t, seq, q, qd, tau_cmd, tau_s
    i, seen = 1, 0
    for _ in range(6):
        if i >= n or (p[i] & 0xE0) != 0xA0:  # a fixstr key
            return False, t, seq, q, qd, tau_cmd, tau_s
        ln = p[i] & 0x1F
        i += 1
        if i + ln >= n:
            return False, t, seq, q, qd, tau_cmd, tau_s
        key = -1
        c0 = p[i]
        if ln == 1 and c0 == 116:  # t
            key = 0
        elif ln == 3 and c0 == 115 and p[i + 1] == 101 and p[i + 2] == 113:  # seq
            key = 1
        elif ln == 1 and c0 == 113:  # q
            key = 2
        elif ln == 2 and c0 == 113 and p[i + 1] == 100:  # qd
            key = 3
        elif ln == 7 and c0 == 116 and p[i + 1] == 97 and p[i + 2] == 117 and p[i + 3] == 95:  # tau_...
            if p[i + 4] == 99 and p[i + 5] == 109 and p[i + 6] == 100:  # cmd
                key = 4
        elif ln == 5 and c0 == 116 and p[i + 1] == 97 and p[i + 2] == 117 and p[i + 3] == 95 and p[i + 4] == 115:
            key = 5  # tau_s
        if key < 0 or (seen >> key) & 1:
            return False, t, seq, q, qd, tau_cmd, tau_s
        seen |= 1 << key
        i += ln
        tag = p[i]
        i += 1
        if key == 1:
            if tag <= 0x7F:  # a positive fixint
                width = 0
            elif 0xCC <= tag <= 0xCF:  # uint 8, 16, 32, 64
                width = 1 << (tag - 0xCC)
            else:
                return False, t, seq, q, qd, tau_cmd, tau_s
            if i + width > n:
                return False, t, seq, q, qd, tau_cmd, tau_s
            v = tag if width == 0 else 0
            for k in range(width):
                if k == 0 and width == 8 and p[i] != 0:  # 2**56 or more
                    return False, t, seq, q, qd, tau_cmd, tau_s
                v = (v << 8) | p[i + k]
            if v >= _SEQ_EXACT:
                return False, t, seq, q, qd, tau_cmd, tau_s
            seq = v
            i += width
            continue
        if tag != 0xCB or i + 8 > n:  # a float64
            return False, t, seq, q, qd, tau_cmd, tau_s
        finite, x = _float64_be(p, i)
        if not finite:
            return False, t, seq, q, qd, tau_cmd, tau_s
        i += 8
        if key == 0:
            t = x
        elif key == 2:
            q = x
        elif key == 3:
            qd = x
        elif key == 4:
            tau_cmd = x
        else:
            tau_s = x
    return i == n, t, seq, q, qd, tau_cmd, tau_s


@_inline
def _keep_residual(m: Any, L: F64, o: int, t: float, seq: int, e: float, flag: bool) -> None:
    """This sample's residual into the record's ``best_*`` fields (state row ``o``)."""
    m.best_t, m.best_seq, m.best_e, m.best_threshold = t, seq, e, L[o, S_THR]
    m.best_tau_f, m.best_tau_f_hat, m.best_flag = L[o, S_TAUF], L[o, S_TFH], 1.0 if flag else 0.0
    for j in range(4):
        m.best_theta[j] = L[o, S_TH + j]


# a ResidualBatchMsg's keys as msgpack writes them (fixstr each), one after the other, and where each starts
_KEY_BYTES = np.frombuffer(b"".join(bytes([0xA0 | len(k)]) + k.encode() for k in BATCH_KEYS), dtype=np.uint8).copy()
_KEY_AT = np.cumsum(np.array([0] + [1 + len(k) for k in BATCH_KEYS], dtype=np.int64))


@_inline
def _put_key(buf: NDArray[np.uint8], i: int, key: int) -> int:
    for j in range(_KEY_AT[key], _KEY_AT[key + 1]):
        buf[i] = _KEY_BYTES[j]
        i += 1
    return i


@_inline
def _put_be(buf: NDArray[np.uint8], i: int, bits: int, nbytes: int) -> int:
    for k in range(nbytes):
        buf[i + k] = (bits >> (8 * (nbytes - 1 - k))) & 0xFF
    return i + nbytes


@_inline
def _put_uint(buf: NDArray[np.uint8], i: int, v: int) -> int:
    """A non-negative integer, in the fewest bytes (as msgpack-python packs it)."""
    if v < 0x80:
        buf[i] = v
        return i + 1
    if v < 0x100:
        buf[i] = 0xCC
        return _put_be(buf, i + 1, v, 1)
    if v < 0x10000:
        buf[i] = 0xCD
        return _put_be(buf, i + 1, v, 2)
    if v < 0x100000000:
        buf[i] = 0xCE
        return _put_be(buf, i + 1, v, 4)
    buf[i] = 0xCF
    return _put_be(buf, i + 1, v, 8)


@_inline
def _put_array(buf: NDArray[np.uint8], i: int, n: int) -> int:
    if n < 16:
        buf[i] = 0x90 | n
        return i + 1
    buf[i] = 0xDC
    return _put_be(buf, i + 1, n, 2)


@_inline
def _put_floats(buf: NDArray[np.uint8], i: int, bits: Any, n: int, col: int) -> int:
    """Column ``col`` of the first ``n`` rows, each a msgpack float64 (0xcb and its big-endian bits)."""
    i = _put_array(buf, i, n)
    for k in range(n):
        buf[i] = 0xCB
        i = _put_be(buf, i + 1, bits[k, col], 8)
    return i


@_jit
def encode_batch(buf: NDArray[np.uint8], module: int, rows: F64, n: int) -> int:
    """The ``ResidualBatchMsg`` of the first ``n`` rows of ``rows`` (each ``t, seq, e, threshold, tau_f,
    tau_f_hat, theta_hat (4), flag``) into ``buf``; the bytes written. The bytes
    :func:`mrr_contract.wire.encode_residual_batch` gives for the same values (a test holds them equal)."""
    bits = rows.view(np.int64)  # each float's bits (int64: shifts and masks stay integers in numba)
    buf[0] = 0x89  # a map of the nine keys
    i = _put_key(buf, 1, 0)
    i = _put_uint(buf, i, module)
    i = _put_key(buf, i, 1)
    i = _put_floats(buf, i, bits, n, 0)
    i = _put_key(buf, i, 2)
    i = _put_array(buf, i, n)
    for k in range(n):
        i = _put_uint(buf, i, int(rows[k, 1]))
    i = _put_key(buf, i, 3)
    i = _put_floats(buf, i, bits, n, 2)
    i = _put_key(buf, i, 4)
    i = _put_floats(buf, i, bits, n, 3)
    i = _put_key(buf, i, 5)
    i = _put_array(buf, i, n)
    for k in range(n):
        buf[i] = 0xC3 if rows[k, 10] != 0.0 else 0xC2
        i += 1
    i = _put_key(buf, i, 6)
    i = _put_floats(buf, i, bits, n, 4)
    i = _put_key(buf, i, 7)
    i = _put_floats(buf, i, bits, n, 5)
    i = _put_key(buf, i, 8)
    i = _put_array(buf, i, n)
    for k in range(n):
        buf[i] = 0x94
        i += 1
        for j in range(4):
            buf[i] = 0xCB
            i = _put_be(buf, i + 1, bits[k, 6 + j], 8)
    return i


@_inline
def _batch_residual(batch: F64, k: int, L: F64, o: int, t: float, seq: int, e: float, flag: bool) -> None:
    """This sample's residual into row ``k`` of the batch (the order of the record's ``best_*`` fields)."""
    batch[k, 0], batch[k, 1], batch[k, 2], batch[k, 3] = t, seq, e, L[o, S_THR]
    batch[k, 4], batch[k, 5], batch[k, 10] = L[o, S_TAUF], L[o, S_TFH], 1.0 if flag else 0.0
    for j in range(4):
        batch[k, 6 + j] = L[o, S_TH + j]


@_jit
def lane_step(
    L: F64, record: Any, ring: F64, since: F64, batch: F64, buf: NDArray[np.uint8], p: bytes, lag: float
) -> int:
    """One sample of a :class:`~module_agent.monitor.ModuleMonitor` on its lane: decode, order, detect, keep, thin.

    ``L`` rows: the detector's constants and its two state rows; ``record`` the monitor's fields (the bytes of one
    element of :data:`~module_agent.kernel_layout.MONITOR_RECORD`); ``ring`` its ``(RING, 5)`` ring of the samples
    before a flag, ``since`` the rows kept since a latched flag (``record.since_n`` of them written). What the pure
    :meth:`ModuleMonitor.on_payload` does for a sample it accepts, line for line, a latched module's flagged
    samples included. Any other sample (not in the usual form, a repeated or earlier seq, refused by the detector,
    the flag that latches, or one more row than ``since`` holds) changes nothing and gives :data:`LANE_FALLBACK`
    (:data:`LANE_FORM` when it is not in the usual form): the pure path takes it. Else a combination of
    :data:`LANE_DUE` and :data:`LANE_CONVERGING`. Batching (``record.batch_size`` > 0), each residual goes into a
    row of ``batch``, and a batch due is encoded into ``buf`` (``record.out_n`` bytes).
    """
    taken, t, seq, _q, qd, tau_cmd, tau_s = decode_sample(p)
    if not taken:
        return LANE_FORM
    m = record.view(MONITOR_RECORD)[0]  # handed over as its bytes: numba types a record array slowly (~0.5 us)
    last = m.seq
    if last >= 0 and seq <= last:  # a duplicate or out of order: rejected by the pure path
        return LANE_FALLBACK
    keep = m.latched and t <= m.watch_until
    if keep and m.since_n >= since.shape[0]:
        return LANE_FALLBACK  # no room left: the pure path makes more
    r = m.cur
    o = 3 - r
    if check(L, L_CONST, L, r, t, qd, tau_s, tau_cmd) != OK:
        return LANE_FALLBACK
    if step(L, L_CONST, L, r, L, o, t, qd, tau_s, tau_cmd) != OK:
        return LANE_FALLBACK
    flag = L[o, S_FAULT] != 0.0
    if flag and not m.latched:
        return LANE_FALLBACK  # the flag that latches: the pure path's
    m.cur = o
    m.accepted_since += 1
    if last >= 0 and seq != last + 1:
        # a gap in seq: samples lost on the way, refused, or never sent
        m.missed += seq - last - 1
        m.missed_since += seq - last - 1
    if not math.isnan(lag) and (math.isnan(m.lag) or lag > m.lag):
        m.lag = lag if lag > 0.0 else 0.0  # a clock a little ahead of the publisher's: no lag
    m.t = t
    m.seq = seq
    e = L[o, S_E]
    if m.latched:
        if keep:  # the rows after the flag, for its diagnosis
            k = m.since_n
            since[k, 0], since[k, 1], since[k, 2], since[k, 3], since[k, 4] = t, e, tau_cmd, qd, tau_s
            m.since_n = k + 1
    else:
        k = m.ring_n % ring.shape[0]
        ring[k, 0], ring[k, 1], ring[k, 2], ring[k, 3], ring[k, 4] = t, e, tau_cmd, qd, tau_s
        m.ring_n += 1
    if flag:  # a latched fault's flag: a new episode after a gap of FLAG_GAP, else the one going on longer
        if math.isnan(m.last_flag_t) or t - m.last_flag_t > FLAG_GAP:
            m.episode_start = t
        else:
            m.longest_flag = max(m.longest_flag, t - m.episode_start)
        m.last_flag_t = t
    out = 0
    if m.batch_size > 0:  # every residual, batch_size to a message; a flag's change ends its batch at once
        k = m.batch_n
        _batch_residual(batch, k, L, o, t, seq, e, flag)
        m.batch_n = k + 1
        if flag != m.last_flag or m.batch_n >= m.batch_size:
            m.last_flag = flag
            m.out_n = encode_batch(buf, m.module, batch, m.batch_n)
            m.batch_n = 0
            out = LANE_DUE
    elif m.every == 1:  # every residual
        _keep_residual(m, L, o, t, seq, e, flag)
        out = LANE_DUE
    elif flag != m.last_flag:
        # a flag rising or falling is news: out now, and a new window from the next sample
        m.last_flag = flag
        m.window_n, m.peak = 0, -1.0
        _keep_residual(m, L, o, t, seq, e, flag)
        out = LANE_DUE
    else:
        # the window's residual of largest |e|
        a = e if e >= 0.0 else -e
        if a > m.peak:
            m.peak = a
            _keep_residual(m, L, o, t, seq, e, flag)
        m.window_n += 1
        if m.window_n >= m.every:
            out = LANE_DUE
            m.window_n, m.peak = 0, -1.0
    if m.dead_zone and (L[o, S_N] == 0.0 or L[o, S_TEL] <= m.t_c):
        out |= LANE_CONVERGING
    return out


# ---------------------------------------------------------------- identification's loops (core.identification)
@_jit
def foh_recurrence(t: F64, C: F64, beta: float) -> F64:
    """:func:`module_agent.core.identification.foh_recurrence` as the recursion itself: ``Y_0 = 0``,
    ``Y_k = exp(-beta (t_k - t_{k-1})) Y_{k-1} + C_{k-1}``."""
    N, p = t.shape[0], C.shape[1]
    Y = np.zeros((N, p))
    for k in range(1, N):
        a = math.exp(-beta * (t[k] - t[k - 1]))
        for j in range(p):
            Y[k, j] = a * Y[k - 1, j] + C[k - 1, j]
    return Y


@_jit
def model_velocity(h: F64, drive: F64, coulomb: F64, v0: float, M: float, B: float, Fs: float, Ftau: float) -> F64:
    """:func:`module_agent.core.identification.model_velocity` line for line."""
    N = h.shape[0] + 1
    out = np.empty(N)
    out[0] = v0
    v = v0
    for k in range(N - 1):
        dr, fc = drive[k], coulomb[k]
        static = fc + Fs * math.exp(-Ftau * v * v)
        if v == 0.0:
            if abs(dr) <= fc + Fs:
                out[k + 1] = 0.0
                continue
            s = 1.0 if dr > 0.0 else -1.0
        else:
            s = 1.0 if v > 0.0 else -1.0
        # M dv/dt = drive - static sgn v - B v, implicit in the viscous term
        nv = (M * v + h[k] * (dr - static * s)) / (M + h[k] * B)
        if v != 0.0 and nv * s < 0.0:
            nv = 0.0  # it stops within the interval
        v = nv
        out[k + 1] = v
    return out
