"""Sample logs (what modules measure) and residual logs (what detectors output), as CSV.

A sample log may also be an MCAP recording of ``mrr record`` (``.mcap``, :mod:`mrr_contract.recording`).

Sample log columns (any order, extra columns ignored, ``#`` lines are comments):

    t        sample time [s]
    module   integer module id, 1 = base
    q        joint angle [rad]
    qd       joint velocity [rad/s]
    tau_cmd  motor torque command, rotor side [Nm]
    tau_s    joint torque sensor, link side [Nm]

Rows of all modules are interleaved in time order; each module's times must
strictly increase. Residual log columns: :data:`RESIDUAL_COLUMNS`. Files ending in
``.gz`` are read and written gzip-compressed.
"""

from __future__ import annotations

import gzip
import io
import os
import tempfile
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from .errors import LogFormatError

__all__ = [
    "RESIDUAL_COLUMNS",
    "ResidualLog",
    "SAMPLE_COLUMNS",
    "SampleLog",
    "atomic_write_text",
    "format_residual_rows",
    "line_of_row",
    "read_residual_log",
    "read_sample_log",
    "write_residual_lines",
    "write_residual_log",
    "write_sample_log",
]

SAMPLE_COLUMNS = ("t", "module", "q", "qd", "tau_cmd", "tau_s")
RESIDUAL_COLUMNS = (
    "t",
    "module",
    "e",
    "threshold",
    "fault",
    "tau_f",
    "tau_f_hat",
    "theta_0",
    "theta_1",
    "theta_2",
    "theta_3",
)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SampleLog:
    """A parsed sample log; arrays are in file row order."""

    path: str
    t: F64
    module: NDArray[np.int64]
    q: F64
    qd: F64
    tau_cmd: F64
    tau_s: F64
    comments: tuple[str, ...] = ()
    # what a reader should be told: an unfinished recording read up to its cut, ...
    warnings: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def module_ids(self) -> list[int]:
        """Module ids present, in increasing order."""
        return [int(m) for m in np.unique(self.module)]

    def rows_of(self, module_id: int) -> NDArray[np.intp]:
        """Row indices of one module's samples."""
        return np.flatnonzero(self.module == module_id)


@dataclass(frozen=True)
class ResidualLog:
    """A parsed residual log (columns of :data:`RESIDUAL_COLUMNS`)."""

    path: str
    columns: dict[str, F64]

    def __getitem__(self, name: str) -> F64:
        return self.columns[name]


def _open_text(path: Path, mode: str) -> IO[str]:
    """Text file, gzip-compressed when the name ends in .gz; a UTF-8 byte-order mark is skipped when reading."""
    encoding = "utf-8-sig" if "r" in mode else "utf-8"
    if path.suffix == ".gz":
        # mtime=0: the same content gives the same bytes
        raw = gzip.GzipFile(path, mode + "b", mtime=0)
        return io.TextIOWrapper(raw, encoding=encoding, newline="")
    return open(path, mode, encoding=encoding, newline="")


def _raw_lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of every line, decoded one by one so a bad byte is pinned to its line."""
    try:
        with gzip.GzipFile(path, "rb") if path.suffix == ".gz" else open(path, "rb") as f:
            for lineno, raw in enumerate(f, start=1):
                try:
                    yield lineno, raw.decode("utf-8-sig" if lineno == 1 else "utf-8")
                except UnicodeDecodeError:
                    raise LogFormatError(str(path), lineno, "not UTF-8 text") from None
    except OSError as exc:
        raise LogFormatError(str(path), None, f"cannot read: {exc.strerror or exc}") from exc
    except (EOFError, zlib.error) as exc:
        raise LogFormatError(str(path), None, f"cannot read: truncated or corrupt ({exc})") from exc


def _data_lines(path: Path) -> Iterator[tuple[int, str]]:
    """(line number, text) of each data line: as numpy's reader, text after ``#`` is a comment."""
    for lineno, line in _raw_lines(path):
        s = line.split("#", 1)[0].strip()
        if s:
            yield lineno, s


def _header(path: Path, required: tuple[str, ...]) -> tuple[int, list[str], list[str]]:
    """Header line number, its column names, and the leading comments."""
    comments: list[str] = []
    for lineno, line in _raw_lines(path):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            comments.append(s[1:].strip())
            continue
        names = [c.strip() for c in s.split(",")]
        missing = [c for c in required if c not in names]
        if missing:
            raise LogFormatError(
                str(path),
                lineno,
                f"header lacks column(s) {', '.join(missing)}; it must name {', '.join(required)}",
            )
        dup = sorted({c for c in names if names.count(c) > 1})
        if dup:
            raise LogFormatError(str(path), lineno, f"header repeats column(s) {', '.join(dup)}")
        return lineno, names, comments
    raise LogFormatError(str(path), None, "empty log: no header line")


def _is_number(text: str) -> bool:
    """The float grammar of numpy's reader (Python's, less the digit separators ``_``)."""
    if "_" in text:
        return False
    try:
        float(text)
    except ValueError:
        return False
    return True


def _locate_parse_error(path: Path, header_line: int, names: list[str], wanted: list[str], why: str) -> LogFormatError:
    """Rescan line by line, with the fast reader's rules, for the first row it rejected."""
    idx = [names.index(c) for c in wanted]
    need = max(idx) + 1
    for lineno, s in _data_lines(path):
        if lineno <= header_line:
            continue
        fields = s.split(",")
        if len(fields) < need:
            return LogFormatError(str(path), lineno, f"{len(fields)} fields, the header has {len(names)}")
        for name, i in zip(wanted, idx, strict=True):
            if not _is_number(fields[i].strip()):
                return LogFormatError(str(path), lineno, f"column {name!r}: {fields[i].strip()!r} is not a number")
    return LogFormatError(str(path), None, f"could not be parsed as CSV numbers: {why}")


def line_of_row(path: str | Path, row: int) -> int | None:
    """1-based file line of the 0-based data row ``row`` of a log (for error messages); ``None`` for an MCAP file."""
    p = Path(path)
    if _is_mcap(p):
        return None
    try:
        header_line, _, _ = _header(p, ())
        for k, (lineno, _) in enumerate(ln for ln in _data_lines(p) if ln[0] > header_line):
            if k == row:
                return lineno
    except LogFormatError:
        return None
    return None


def _read_table(path: Path, required: tuple[str, ...]) -> tuple[F64, int, list[str]]:
    header_line, names, comments = _header(path, required)
    wanted = list(required)
    usecols = [names.index(c) for c in wanted]
    try:
        # numpy's C reader: fast path; on any error we rescan for a precise message
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": reported below
            data = np.loadtxt(
                path,
                delimiter=",",
                skiprows=header_line,
                usecols=usecols,
                comments="#",
                ndmin=2,
                dtype=np.float64,
                encoding="utf-8",
            )
    except (ValueError, UnicodeDecodeError) as exc:
        raise _locate_parse_error(path, header_line, names, wanted, str(exc)) from None
    except (EOFError, OSError, zlib.error) as exc:
        raise LogFormatError(str(path), None, f"cannot read: truncated or corrupt ({exc})") from exc
    if data.shape[0] == 0:
        raise LogFormatError(str(path), None, "no data rows after the header")
    return data, header_line, comments


def _is_mcap(path: Path) -> bool:
    """An MCAP recording, or one ``mrr record`` did not finish (``RUN.mcap.part``)."""
    name = path.name.lower()
    return name.endswith(".mcap") or name.endswith(".mcap.part")


def read_sample_log(path: str | Path) -> SampleLog:
    """Parse and validate a sample log: CSV (``.csv``, ``.csv.gz``) or an MCAP recording (``.mcap``).

    An MCAP file's ``/module/<id>/sample`` messages are read by
    :func:`mrr_contract.recording.read_mcap_samples`, with the same checks.

    Raises:
        LogFormatError: with the line number (CSV) and the reason, for the first problem found:
            a missing column, a field that is not a number, a non-finite value, a module
            id that is not a positive integer, or a module whose times do not increase.
    """
    p = Path(path)
    if _is_mcap(p):
        from .recording import read_mcap_samples  # noqa: PLC0415 - the mcap library loads for MCAP files only

        return read_mcap_samples(p)
    data, _, comments = _read_table(p, SAMPLE_COLUMNS)
    t, mod, q, qd, tau_cmd, tau_s = data.T

    def fail(row: int, reason: str) -> LogFormatError:
        return LogFormatError(str(p), line_of_row(p, row), reason)

    finite = np.isfinite(data)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise fail(int(row), f"column {SAMPLE_COLUMNS[col]!r} is {float(data[row, col])!r}; values must be finite")
    bad_mod = (mod < 1) | (mod != np.round(mod)) | (mod > 2**31)
    if bad_mod.any():
        row = int(np.flatnonzero(bad_mod)[0])
        raise fail(row, f"column 'module' is {float(mod[row])!r}; module ids are integers from 1 to 2^31")
    module = mod.astype(np.int64)
    for m in np.unique(module):
        rows = np.flatnonzero(module == m)
        dt = np.diff(t[rows])
        if (dt <= 0).any():
            k = int(np.flatnonzero(dt <= 0)[0])
            row = int(rows[k + 1])
            what = "repeats" if dt[k] == 0 else "goes back from"
            raise fail(
                row, f"module {int(m)}: t={float(t[row])!r} {what} t={float(t[rows[k]])!r} of its previous sample"
            )
    return SampleLog(str(p), t.copy(), module, q.copy(), qd.copy(), tau_cmd.copy(), tau_s.copy(), tuple(comments))


def read_residual_log(path: str | Path) -> ResidualLog:
    """Parse a residual log written by :func:`write_residual_log`."""
    p = Path(path)
    data, _, _ = _read_table(p, RESIDUAL_COLUMNS)
    return ResidualLog(str(p), {name: data[:, j].copy() for j, name in enumerate(RESIDUAL_COLUMNS)})


def _atomic_write(path: Path, write: Callable[[IO[str]], None]) -> None:
    """Write through a temporary file in the same folder, renamed into place when complete."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # same suffix as the target, so a .gz target is compressed
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".part{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp makes the file private; give it the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        with _open_text(tmp_path, "w") as f:
            write(f)
        tmp_path.replace(path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place (complete file or none)."""

    def write(f: IO[str]) -> None:
        f.write(text)

    _atomic_write(Path(path), write)


def _write_lines(path: str | Path, columns: Sequence[str], lines: Sequence[str], comments: list[str] | None) -> None:
    """A log, atomically: ``#`` comments, the header, then the CSV ``lines`` (each with its newline)."""

    def write(f: IO[str]) -> None:
        for c in comments or []:
            f.write(f"# {c}\n")
        f.write(",".join(columns) + "\n")
        chunk = 65536
        for i in range(0, len(lines), chunk):
            f.write("".join(lines[i : i + chunk]))

    _atomic_write(Path(path), write)


def write_sample_log(path: str | Path, log: SampleLog, comments: list[str] | None = None) -> None:
    """Write a sample log atomically (complete file or none); ``log.path`` is not used."""
    fmt = "%.15g,%d,%.12g,%.12g,%.12g,%.12g\n"
    rows = zip(
        log.t.tolist(),
        log.module.tolist(),
        log.q.tolist(),
        log.qd.tolist(),
        log.tau_cmd.tolist(),
        log.tau_s.tolist(),
        strict=True,
    )
    _write_lines(path, SAMPLE_COLUMNS, list(map(fmt.__mod__, rows)), comments)


_RESIDUAL_FORMAT = "%.15g,%d,%.9g,%.9g,%d,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n"


def format_residual_rows(rows: Sequence[tuple[float, ...]]) -> list[str]:
    """CSV lines (with newline) of residual rows holding the values of :data:`RESIDUAL_COLUMNS`."""
    return list(map(_RESIDUAL_FORMAT.__mod__, rows))


def write_residual_lines(path: str | Path, lines: Sequence[str], comments: list[str] | None = None) -> None:
    """Write a residual log atomically from lines made by :func:`format_residual_rows`."""
    _write_lines(path, RESIDUAL_COLUMNS, lines, comments)


def write_residual_log(path: str | Path, rows: Sequence[tuple[float, ...]], comments: list[str] | None = None) -> None:
    """Write a residual log atomically; each row holds the values of :data:`RESIDUAL_COLUMNS`."""
    write_residual_lines(path, format_residual_rows(rows), comments)
