"""The detector compiled with numba, for speed offline (``mrr detect``, ``mrr calibrate``, the study).

numba is a dependency of mrr-fdi (pyarrow too, for the logs' fast reader and writer), so this is the default
path. Where numba cannot be imported, or with ``MRR_ENGINE=python`` in the environment, nothing here is used
and the pure-Python forms run, held equal to these by the tests below.

One scalar kernel, :func:`_step`, is the arithmetic of :meth:`FaultDetector.step
<module_agent.core.detector.FaultDetector.step>` line for line (eq (5), (9)-(11), (18)-(34), (53);
the same discretization, the same order of operations). Two drivers call it:

- :func:`run_detector_arrays`: one module's whole log in one call (what ``mrr detect`` runs);
- :class:`CompiledBatchFaultDetector`: ``N`` detectors stepped together, the interface of
  :class:`~module_agent.core.BatchFaultDetector` (what the study runs).

``tests/module_agent/test_compiled.py`` holds both to the pure forms to 1e-12, bad samples included:
a sample the kernel refuses is handed back to the pure form, which raises its own error.

State of one detector, a float64 vector (indices ``_S_*``); constants, another (``_C_*``).
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mrr_contract.errors import DetectorStateError, NonFiniteSampleError, SampleOrderError, SampleRangeError
from mrr_contract.logs import RESIDUAL_COLUMNS, RESIDUAL_PRECISION, format_residual_table

from .core import BatchFaultDetector, DetectorParams, FaultDetector, ModuleModel
from .core.batch import check_run_inputs, check_step_shapes, params_per_detector
from .core.identification import IdentificationKernels
from .kernel_layout import (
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
    C_LEN,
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
    LANE_ROWS,
    MONITOR_RECORD,
    NONFINITE,
    OK,
    ORDER,
    OUT_COLUMNS,
    RANGE,
    S_BOUND,
    S_COEF,
    S_D,
    S_E,
    S_FAULT,
    S_HC,
    S_KF,
    S_LEN,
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
)

__all__ = [
    "CompiledBatchFaultDetector",
    "OUT_COLUMNS",
    "available",
    "batch_detector",
    "constants",
    "csv_writer",
    "engine",
    "lane_kernel",
    "residual_csv",
    "run_detector_arrays",
    "set_state_row",
    "state_row",
    "threads",
    "warm_up",
    "warm_up_lane",
]

F64 = NDArray[np.float64]


def engine() -> str:
    """``"compiled"`` when numba is installed and ``MRR_ENGINE`` is not ``python``, else ``"python"``."""
    return "compiled" if available() else "python"


def available() -> bool:
    """Whether the compiled kernels can run here (numba importable, not switched off by ``MRR_ENGINE=python``)."""
    if os.environ.get("MRR_ENGINE", "").strip().lower() == "python":
        return False
    return _kernels() is not None


def _kernels() -> ModuleType | None:
    """:mod:`module_agent._kernels`, or ``None`` where numba cannot be imported."""
    try:
        from . import _kernels as kernels  # noqa: PLC0415 - numba loads only when asked for
    except ImportError:
        return None
    return kernels


def _text_kernels() -> ModuleType | None:
    """:mod:`module_agent._text_kernels` (the CSV writer), or ``None`` where numba cannot be imported."""
    try:
        from . import _text_kernels as kernels  # noqa: PLC0415 - numba loads only when asked for
    except ImportError:
        return None
    return kernels


def threads() -> int:
    """Threads the compiled batch form spreads its detectors over (numba's; ``NUMBA_NUM_THREADS`` sets it)."""
    kernels = _kernels()
    return int(kernels.numba.get_num_threads()) if kernels is not None else 1


def warm_up(csv: bool = False) -> None:
    """Load the compiled kernel (from numba's cache; compiled on the first use on a machine) ahead of its first use,
    and with ``csv`` the CSV writer's (:func:`residual_csv`).

    Loading costs ~0.3 s of CPU (most of it numba setting up its compiler's target, once a process),
    compiling ~5 s once (~3 s more for the CSV writer); a caller may do it on a thread while it reads
    (numba's loading holds the GIL; pyarrow's reading releases it).
    """
    if csv and available():
        b"".join(residual_csv(np.zeros((len(RESIDUAL_COLUMNS), 1))))
    if available():
        # into an array of its own, and into a strided view: a module's columns of a log whose modules take turns
        # (mrr detect's table)
        for out in (None, np.empty((len(OUT_COLUMNS), 4))[:, ::2]):
            det = FaultDetector(ModuleModel(1e-5, 100.0, 0.0, 0.0), DetectorParams((0.1, 0.01, 0.01, 100.0)))
            run_detector_arrays(det, np.array([0.0, 1e-3]), np.zeros(2), np.zeros(2), np.zeros(2), out=out)


def warm_up_lane() -> bool:
    """Load (or on a machine's first use, compile: ~3 s) the monitor's lane kernel before its first sample, so
    that the samples of the first seconds do not wait for it. Whether the lane can run here."""
    kernel = lane_kernel()
    if kernel is None:
        return False
    L = np.zeros((LANE_ROWS, C_LEN))
    # not a sample: refused before anything is read
    record = np.zeros(1, dtype=MONITOR_RECORD).view(np.uint8)
    kernel(L, record, np.zeros((1, 5)), np.zeros((0, 5)), np.zeros((0, 11)), np.zeros(0, dtype=np.uint8), b"", math.nan)
    return True


def identification_kernels() -> IdentificationKernels | None:
    """Identification's two loops compiled (:func:`module_agent._kernels.foh_recurrence`, ``model_velocity``), for
    :func:`~module_agent.core.identification.kernels_in_use`; ``None`` when they cannot run here. Held to the numpy
    forms by ``tests/module_agent/test_compiled.py``."""
    kernels = _kernels() if available() else None
    if kernels is None:
        return None
    return IdentificationKernels(recurrence=kernels.foh_recurrence, velocity=kernels.model_velocity)


def lane_kernel() -> Any:
    """The compiled lane's step (:func:`module_agent._kernels.lane_step`), or ``None`` when it cannot run here."""
    return _kernels().lane_step if available() else None  # type: ignore[union-attr]


def constants(det: FaultDetector) -> F64:
    """The kernel's constants of one detector, taken from the detector so both use the same numbers."""
    c = np.zeros(C_LEN)
    c[C_M], c[C_MA], c[C_MB], c[C_IG] = det._M, det._M_alpha, det._M_beta, det._inv_gamma
    c[C_G1], c[C_G2], c[C_ALPHA], c[C_BETA] = det._g1, det._g2, det._alpha, det._beta
    c[C_SIG0], c[C_M0], c[C_EPS], c[C_UNTIL], c[C_RHOC] = det._sigma0, det._M0, det._eps, det._until, det._rho_c
    c[C_ADAPT], c[C_BOUNDED], c[C_LIM], c[C_GDIAG] = float(det._adapt), float(det._bounded), det._lim, det._G_diag
    c[C_G : C_G + 16] = np.asarray(det._G).ravel()
    c[C_GD : C_GD + 4] = (det._Gd0, det._Gd1, det._Gd2, det._Gd3)
    lam, V = det._G_eig
    c[C_LAM : C_LAM + 4] = lam
    c[C_V : C_V + 16] = np.asarray(V).ravel()
    c[C_W : C_W + 4] = det._w
    c[C_B0] = det._b0
    return c


# the kernel's state row, field by field: the detector's snapshot keys, where each starts, how many floats
_ROW = (
    ("theta_hat", S_TH, 4), ("_t0", S_T0, 1), ("_t_prev", S_TPREV, 1), ("n_samples", S_N, 1), ("tau_f", S_TAUF, 1),
    ("_d", S_D, 1), ("Y_f", S_YF, 4), ("k_f", S_KF, 1), ("_u", S_U, 6), ("_h_cached", S_HC, 1), ("_coef", S_COEF, 3),
    ("e", S_E, 1), ("threshold", S_THR, 1), ("bound", S_BOUND, 1), ("sigma_s", S_SIG, 1), ("tau_f_hat", S_TFH, 1),
    ("t_elapsed", S_TEL, 1), ("fault", S_FAULT, 1),
)  # fmt: skip


def state_row(det: FaultDetector) -> F64:
    """The detector's state as the kernel's row (through its :meth:`~FaultDetector.snapshot`)."""
    snap = det.snapshot()
    s = np.zeros(S_LEN)
    for name, i, width in _ROW:
        s[i : i + width] = np.asarray(snap[name], dtype=np.float64)
    return s


def set_state_row(det: FaultDetector, s: F64) -> None:
    """The kernel's row back into the detector (through its :meth:`~FaultDetector.restore`)."""
    v = s.tolist()
    det.restore({name: v[i] if width == 1 else v[i : i + width] for name, i, width in _ROW})


def run_detector_arrays(
    det: object,
    t: F64,
    qd: F64,
    tau_s: F64,
    tau_cmd: F64,
    out: F64 | None = None,
    at: NDArray[np.intp] | None = None,
) -> tuple[F64, int] | None:
    """Step a :class:`FaultDetector` through one module's samples in compiled code.

    Args:
        det: the detector; its state is advanced as by its own :meth:`~FaultDetector.step`.
        t, qd, tau_s, tau_cmd: the module's samples in time order [s, rad/s, Nm, Nm].
        out: where to write, a row per entry of :data:`OUT_COLUMNS` (rows may be views of a larger array);
            default a new ``(10, T)`` array.
        at: the column of ``out`` of each sample (default ``0 .. T-1``).

    Returns:
        ``(out, taken)``: the ``taken`` first samples' outputs are in ``out``, and ``det`` has stepped
        through those. ``taken < T`` means sample ``taken`` is
        refused: step it with ``det.step`` for the exact error. ``None`` when the kernels cannot run
        here or ``det`` is not exactly a :class:`FaultDetector` (the caller runs the pure form).
    """
    kernels = _kernels() if available() else None
    if kernels is None or type(det) is not FaultDetector:
        return None
    c = constants(det)[None, :]
    s = state_row(det)[None, :]
    T = t.shape[0]
    if out is None:
        out = np.empty((len(OUT_COLUMNS), T))
    cols = np.arange(T, dtype=np.int64) if at is None else np.asarray(at, dtype=np.int64)
    if out.shape[0] < len(OUT_COLUMNS) or cols.shape != (T,):
        raise ValueError(f"out needs {len(OUT_COLUMNS)} rows and at {T} columns; got {out.shape} and {cols.shape}")
    arrays = [np.ascontiguousarray(x, dtype=np.float64) for x in (t, qd, tau_s, tau_cmd)]
    taken = int(kernels.run_one(c, s, *arrays, out, cols))
    set_state_row(det, s[0])
    return out, taken


# rows a call of the CSV writer's kernel formats (~4 MB of text), and how many calls run ahead of the writing
_CSV_BLOCK = 32_768
_CSV_AHEAD = 4


def residual_csv(table: F64) -> Iterator[bytes]:
    """A residual table's CSV lines in compiled code, in pieces (UTF-8, in order), byte for byte the text of
    :func:`mrr_contract.logs.format_residual_table` (``tests/module_agent/test_text_kernels.py``).

    The pieces are formatted on :func:`threads` threads (the kernel releases the GIL), a few ahead of the
    one asked for. A line the kernel cannot be sure of (:mod:`module_agent._text_kernels`: a rounding tie,
    a value beyond 1e-40 .. 1e40) is written by Python's ``%`` in its place.

    Args:
        table: a row per column of :data:`~mrr_contract.logs.RESIDUAL_COLUMNS`, a column per sample.

    Raises:
        RuntimeError: the compiled kernels cannot run here (:func:`csv_writer` says whether they can).
    """
    kernels = _text_kernels() if available() else None
    if kernels is None:
        raise RuntimeError("the compiled CSV writer needs numba, which mrr-fdi depends on: pip install numba")
    if table.ndim != 2 or table.shape[0] != len(RESIDUAL_COLUMNS):
        raise ValueError(f"a residual table has {len(RESIDUAL_COLUMNS)} rows, one a column; got {table.shape}")
    precision = np.asarray(RESIDUAL_PRECISION, dtype=np.int64)
    room = kernels.FIELD_BYTES * table.shape[0]
    n = table.shape[1]

    def block(i0: int) -> bytes:
        i1 = min(i0 + _CSV_BLOCK, n)
        buf = np.empty(room * (i1 - i0), dtype=np.uint8)
        starts = np.empty(i1 - i0 + 1, dtype=np.int64)
        unsure = np.empty(i1 - i0, dtype=np.int64)
        size, n_unsure = kernels.format_rows(table, i0, i1, precision, buf, starts, unsure)
        if n_unsure == 0:
            return buf[:size].tobytes()
        pieces, at = [], 0
        for i in unsure[:n_unsure].tolist():
            pieces += [buf[at : starts[i - i0]].tobytes(), format_residual_table(table[:, i : i + 1])[0].encode()]
            at = int(starts[i - i0 + 1])
        return b"".join([*pieces, buf[at:size].tobytes()])

    with ThreadPoolExecutor(max_workers=max(1, threads()), thread_name_prefix="mrr-csv") as pool:
        ahead: deque[Future[bytes]] = deque()
        for i0 in range(0, n, _CSV_BLOCK):
            ahead.append(pool.submit(block, i0))
            if len(ahead) > _CSV_AHEAD:
                yield ahead.popleft().result()
        while ahead:
            yield ahead.popleft().result()


def csv_writer() -> Callable[[F64], Iterator[bytes]] | None:
    """:func:`residual_csv` where the compiled kernels can run here, else ``None`` (Python's ``%`` writes)."""
    return residual_csv if available() and _text_kernels() is not None else None


def batch_detector(
    models: Sequence[ModuleModel], params: Sequence[DetectorParams] | DetectorParams
) -> BatchFaultDetector | CompiledBatchFaultDetector:
    """The compiled batch form when it can run here, else :class:`BatchFaultDetector` (same interface)."""
    return CompiledBatchFaultDetector(models, params) if available() else BatchFaultDetector(models, params)


class CompiledBatchFaultDetector:
    """``N`` detectors stepped together in compiled code: :class:`BatchFaultDetector`'s interface.

    Raises:
        RuntimeError: numba is not installed (see :func:`available`).
    """

    def __init__(self, models: Sequence[ModuleModel], params: Sequence[DetectorParams] | DetectorParams) -> None:
        kernels = _kernels()
        if kernels is None:
            raise RuntimeError("the compiled detector needs numba, which mrr-fdi depends on: pip install numba")
        self._k = kernels
        plist = params_per_detector(models, params)
        self.n = len(plist)
        self.models = list(models)
        self.params = plist
        dets = [FaultDetector(m, p) for m, p in zip(self.models, plist, strict=True)]
        self._C = np.stack([constants(d) for d in dets])
        self._S0 = np.stack([state_row(d) for d in dets])
        self.reset()

    def reset(self) -> None:
        """Forget all samples; every ``theta_hat`` returns to its ``theta_hat(0)``."""
        self._S = self._S0.copy()
        self._O = np.empty_like(self._S)
        self.n_samples = 0

    def _col(self, i: int) -> F64:
        out: F64 = self._S[:, i].copy()
        return out

    e = property(lambda self: self._col(S_E), doc="eq (25) [Nm], shape (N,)")
    threshold = property(lambda self: self._col(S_THR), doc="rho of eq (53) / (31) [Nm]")
    bound = property(lambda self: self._col(S_BOUND), doc="eq (30)'s bound in the threshold [Nm]")
    tau_f = property(lambda self: self._col(S_TAUF), doc="eq (18) [Nm]")
    tau_f_hat = property(lambda self: self._col(S_TFH), doc="eq (32) [Nm]")
    sigma_s = property(lambda self: self._col(S_SIG), doc="eq (34)'s sigma")
    t_elapsed = property(lambda self: self._col(S_TEL), doc="time since each first sample [s]")

    @property
    def fault(self) -> NDArray[np.bool_]:
        """``|e| > threshold`` per detector."""
        out: NDArray[np.bool_] = self._S[:, S_FAULT] != 0.0
        return out

    @property
    def theta_hat(self) -> F64:
        """Current estimates ``(B, Fc, Fs, Ftau)``, shape ``(N, 4)``."""
        return self._S[:, S_TH : S_TH + 4].copy()

    @property
    def Y_f(self) -> F64:
        """Filtered regressors of eq (23), shape ``(N, 4)``."""
        return self._S[:, S_YF : S_YF + 4].copy()

    def step(self, t: ArrayLike, qd: ArrayLike, tau_s: ArrayLike, tau_cmd: ArrayLike) -> NDArray[np.bool_]:
        """One sample per detector, as :meth:`BatchFaultDetector.step`; the same errors, no change on one."""
        cols = [np.ascontiguousarray(x, dtype=np.float64) for x in (t, qd, tau_s, tau_cmd)]
        check_step_shapes(self.n, *cols)
        status, j = self._k.step_all(self._C, self._S, self._O, *cols)
        if status != OK:
            self._raise(int(status), int(j), cols)
        self._S, self._O = self._O, self._S
        self.n_samples += 1
        return self.fault

    def run(
        self,
        t: ArrayLike,
        qd: ArrayLike,
        tau_s: ArrayLike,
        tau_cmd: ArrayLike,
        *,
        outputs: Sequence[str] = ("e", "threshold", "fault", "tau_f", "tau_f_hat", "theta_hat"),
    ) -> dict[str, F64]:
        """``T`` steps in one compiled call, as :meth:`BatchFaultDetector.run` (arrays of shape ``(T, N)``)."""
        # column-major: each detector's samples contiguous, as the kernel walks them
        cols = [np.asfortranarray(np.asarray(x, dtype=np.float64)) for x in (t, qd, tau_s, tau_cmd)]
        T = check_run_inputs(self.n, cols, outputs)
        # where each output is in a detector's state row
        where = {"e": [S_E], "threshold": [S_THR], "fault": [S_FAULT], "tau_f": [S_TAUF]}
        where |= {"tau_f_hat": [S_TFH], "bound": [S_BOUND], "theta_hat": list(range(S_TH, S_TH + 4))}
        keep = np.array([i for name in outputs for i in where[name]], dtype=np.int64)
        raw = np.empty((keep.size, self.n, T))
        taken, status, j = self._k.run_all(self._C, self._S, *cols, keep, raw)
        self.n_samples += int(taken)
        if status != OK:
            self._raise(int(status), int(j), [c[taken] for c in cols])
        out: dict[str, F64] = {}
        i = 0
        for name in outputs:
            width = len(where[name])
            out[name] = np.ascontiguousarray(raw[i].T if width == 1 else raw[i : i + width].transpose(2, 1, 0))
            i += width
        return out

    def _raise(self, status: int, j: int, cols: list[F64]) -> None:
        t = cols[0]
        if status == NONFINITE:
            raise NonFiniteSampleError("non-finite value in a batch sample")
        if status == RANGE:
            raise SampleRangeError("batch sample value beyond max_abs_input")
        if status == ORDER:
            prev = float(self._S[j, S_TPREV])
            raise SampleOrderError(f"detector {j}: t={float(t[j])!r} is not after {prev!r}")
        raise DetectorStateError(f"detector {j}: sample at t={float(t[j])!r} would make its state non-finite")
