"""numba kernel that writes a residual table as CSV text: printf's ``%.Pg`` and ``%d``, byte for byte.

Imported only by :mod:`module_agent.compiled`, when numba is installed; cached by numba beside this
file. The text is what CPython's ``%`` operator writes with the precisions of
:data:`mrr_contract.logs.RESIDUAL_PRECISION` (:func:`~mrr_contract.logs.format_residual_table`), which
``tests/module_agent/test_text_kernels.py`` holds it to: a CSV residual log is the same file whichever
engine wrote it.

Rounding to ``P`` significant digits must be exact, as printf's is. A value ``x`` is scaled by
``10**k`` in double-double arithmetic (Dekker's exact product, ``10**k`` as the sum of two doubles),
which knows ``x * 10**k`` to about ``2**-104`` of itself: far inside the ``1e-9`` margin kept around
a rounding tie. A value whose scaled fraction falls inside that margin (an exact tie, which printf
rounds to even, or one too close to call), a value outside ``1e-40 .. 1e40`` and a ``%d`` field that
is not an integer are left *unsure*: their rows are written by Python's ``%`` instead (none in the
600 000 rows of ``benchmarks/bench_detector.py``'s log).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["FIELD_BYTES", "POW_MAX", "POW_MIN", "format_rows"]

F64 = NDArray[np.float64]

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")

# the scalings 10**k, k in POW_MIN .. POW_MAX, as double-doubles: hi the double nearest 10**k, lo the double
# nearest what remains (exact fractions, so each pair is 10**k to ~2**-106 of itself)
POW_MIN, POW_MAX = -60, 60
_exact = [Fraction(10) ** k for k in range(POW_MIN, POW_MAX + 1)]
_POW_HI = np.array([float(p) for p in _exact])
_POW_LO = np.array([float(p - Fraction(float(p))) for p in _exact])
# 10**n as exact integers and doubles, n = 0 .. 17
_TEN_INT = np.array([10**n for n in range(18)], dtype=np.int64)
_TEN = np.array([float(10**n) for n in range(18)])
# where a value's scaled fraction is too near a half to round in double-double: left to Python's %
_TIE_MARGIN = 1e-9
# the room a field takes: at most 21 characters ("-0.000123456789012345", "-1.23456789012345e-40"), its comma or
# the newline, and a byte to spare
FIELD_BYTES = 23
_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's splitter of a double into two 26-bit halves


@_inline
def _two_prod(a: float, b: float) -> tuple[float, float]:
    """(p, err) with p = fl(a*b) and p + err = a*b exactly (Dekker; no FMA needed)."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, err


# "00" .. "99": two digits a division
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), dtype=np.uint8).copy()


@_inline
def _put_digits(buf: NDArray[np.uint8], pos: int, d: int, n: int) -> int:
    """The ``n`` decimal digits of ``d >= 0`` (leading zeros written) at ``buf[pos:]``; the position after them."""
    i = pos + n
    while i - pos >= 2:
        q = d // 100
        r = 2 * (d - 100 * q)
        buf[i - 2] = _PAIRS[r]
        buf[i - 1] = _PAIRS[r + 1]
        d = q
        i -= 2
    if i > pos:
        buf[pos] = 48 + d % 10
    return pos + n


@_inline
def _put_point(buf: NDArray[np.uint8], pos: int, d: int, n: int, before: int) -> int:
    """The ``n`` digits of ``d`` with a point after the first ``before`` of them: written one place on, the
    first ``before`` moved back (cheaper than dividing ``d`` by a power of ten not known in advance)."""
    end = _put_digits(buf, pos + 1, d, n)
    for i in range(before):
        buf[pos + i] = buf[pos + 1 + i]
    buf[pos + before] = 46  # '.'
    return end


@_inline
def _put_zeros(buf: NDArray[np.uint8], pos: int, n: int) -> int:
    for i in range(n):
        buf[pos + i] = 48
    return pos + n


@_inline
def _put_int(buf: NDArray[np.uint8], pos: int, x: float) -> tuple[int, bool]:
    """``"%d" % x`` for an integral ``x`` below 2**53 in magnitude; ``False`` (unsure) for any other."""
    if not (abs(x) < 9007199254740992.0) or x != math.floor(x):
        return pos, False
    v = int(x)
    if v < 0:
        buf[pos] = 45  # '-'
        pos += 1
        v = -v
    n = 1
    while n < 17 and v >= _TEN_INT[n]:
        n += 1
    return _put_digits(buf, pos, v, n), True


@_inline
def _put_g(buf: NDArray[np.uint8], pos: int, x: float, P: int) -> tuple[int, bool]:
    """``"%.{P}g" % x`` at ``buf[pos:]`` (1 <= P <= 15): the position after it and whether it is sure."""
    if math.isnan(x):
        buf[pos], buf[pos + 1], buf[pos + 2] = 110, 97, 110  # nan
        return pos + 3, True
    if math.copysign(1.0, x) < 0.0:
        buf[pos] = 45  # '-' (printf writes -0 for negative zero too)
        pos += 1
    a = abs(x)
    if math.isinf(a):
        buf[pos], buf[pos + 1], buf[pos + 2] = 105, 110, 102  # inf
        return pos + 3, True
    if a == 0.0:
        buf[pos] = 48
        return pos + 1, True
    if not (1e-40 <= a <= 1e40):
        return pos, False
    # the decimal exponent E: 10**E <= a < 10**(E+1), estimated from the binary one (a = m * 2**e2, 0.5 <= m < 1)
    # and corrected below when one off
    E = math.floor((math.frexp(a)[1] - 1) * 0.30102999566398120)
    if a >= _POW_HI[E + 1 - POW_MIN]:
        E += 1
    hi = 0.0
    lo = 0.0
    found = False
    for _ in range(4):
        k = P - 1 - E
        if k < POW_MIN or k > POW_MAX:
            return pos, False
        # s = a * 10**k in double-double: hi + lo
        hi, lo = _two_prod(a, _POW_HI[k - POW_MIN])
        lo += a * _POW_LO[k - POW_MIN]
        s = hi + lo
        lo = lo - (s - hi)
        hi = s
        if hi >= _TEN[P]:
            E += 1
        elif hi < _TEN[P - 1]:
            E -= 1
        else:
            found = True
            break
    if not found:
        return pos, False
    # round s to m, an integer of P digits: s = n + f
    n = math.floor(hi)
    f = (hi - n) + lo
    if abs(f - 0.5) < _TIE_MARGIN:
        return pos, False
    m = n + (1 if f > 0.5 else 0)
    if m == _TEN_INT[P]:  # 9.99..95 rounded up to the next power of ten
        m = _TEN_INT[P - 1]
        E += 1
    # %g drops trailing zeros: nd significant digits remain
    nd = P
    while nd > 1 and m % 10 == 0:
        m //= 10
        nd -= 1
    if -4 <= E < P:
        if E >= 0:
            if nd <= E + 1:
                pos = _put_digits(buf, pos, m, nd)
                return _put_zeros(buf, pos, E + 1 - nd), True
            return _put_point(buf, pos, m, nd, E + 1), True
        buf[pos], buf[pos + 1] = 48, 46  # "0."
        pos = _put_zeros(buf, pos + 2, -E - 1)
        return _put_digits(buf, pos, m, nd), True
    # scientific: d[.ddd]e+XX, the exponent at least two digits
    pos = _put_point(buf, pos, m, nd, 1) if nd > 1 else _put_digits(buf, pos, m, 1)
    buf[pos] = 101  # 'e'
    buf[pos + 1] = 45 if E < 0 else 43
    E = abs(E)
    return _put_digits(buf, pos + 2, E, 3 if E >= 100 else 2), True


@_jit
def format_rows(
    table: F64, i0: int, i1: int, precision: NDArray[np.int64], buf: NDArray[np.uint8], starts: NDArray[np.int64],
    unsure: NDArray[np.int64],
) -> tuple[int, int]:  # fmt: skip
    """CSV lines of the columns ``i0 .. i1-1`` of ``table`` (a row per field), written to ``buf``.

    Args:
        table: ``(fields, samples)``; field ``j`` written as ``%.{precision[j]}g``, or as ``%d`` where
            ``precision[j]`` is 0.
        buf: at least ``FIELD_BYTES * fields * (i1 - i0)`` bytes.
        starts: ``i1 - i0 + 1`` entries: where each line starts in ``buf``, and where the last one ends.
        unsure: ``i1 - i0`` entries: the samples (table columns) whose line must be written by Python's ``%``
            instead; their bytes in ``buf`` are to be skipped.

    Returns:
        (bytes written, unsure lines).
    """
    pos = 0
    n_unsure = 0
    fields = table.shape[0]
    for i in range(i0, i1):
        starts[i - i0] = pos
        sure = True
        for j in range(fields):
            if j > 0:
                buf[pos] = 44  # ','
                pos += 1
            p = precision[j]
            if p == 0:
                pos, ok = _put_int(buf, pos, table[j, i])
            else:
                pos, ok = _put_g(buf, pos, table[j, i], p)
            sure = sure and ok
        buf[pos] = 10  # '\n'
        pos += 1
        if not sure:
            unsure[n_unsure] = i
            n_unsure += 1
    starts[i1 - i0] = pos
    return pos, n_unsure
