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
``.gz`` are read and written gzip-compressed; files ending in ``.parquet`` are Parquet
(the same columns; pyarrow, a dependency). With pyarrow installed, CSV is read by its
multithreaded reader, numpy's being the fallback that names any problem.
"""

from __future__ import annotations

import contextlib
import functools
import gzip
import io
import json
import os
import tempfile
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from .errors import LogFormatError

if TYPE_CHECKING:  # the configuration layer loads where a bag is read
    from .config import RobotConfig

__all__ = [
    "RESIDUAL_COLUMNS",
    "RESIDUAL_PRECISION",
    "ResidualLog",
    "SAMPLE_COLUMNS",
    "SampleLog",
    "atomic_write_text",
    "format_residual_rows",
    "format_residual_table",
    "is_parquet",
    "line_of_row",
    "read_residual_log",
    "read_sample_log",
    "row_at",
    "write_residual_lines",
    "write_residual_log",
    "write_residual_table",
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

    @functools.cached_property
    def module_ids(self) -> list[int]:
        """Module ids present, in increasing order (found once: a long log's sort is not free)."""
        return sorted(self.module_rows)

    @functools.cached_property
    def module_rows(self) -> dict[int, slice | NDArray[np.intp]]:
        """Each module's rows in the file, in increasing order, by module id: a slice where the modules take
        turns (row ``i`` holds the ``i % M``-th of the first ``M`` rows' ``M`` modules, as a recorder of a
        chain writes them: a view, no copy), else their indices."""
        module, n = self.module, self.module.size
        head = module[: min(n, 4096)].tolist()
        M = (head.index(head[0], 1) if head.count(head[0]) > 1 else len(head)) if head else 0
        if M and len(set(head[:M])) == M:
            whole = n - n % M
            turns = bool((module[:whole].reshape(-1, M) == module[:M]).all())
            if turns and bool((module[whole:] == module[: n - whole]).all()):
                return {int(m): slice(i, None, M) for m, i in sorted(zip(head[:M], range(M), strict=True))}
        return {int(m): np.flatnonzero(module == m) for m in np.unique(module)}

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


@contextlib.contextmanager
def _writing(path: Path) -> Iterator[IO[bytes]]:
    """A binary file to write, gzip-compressed when the name ends in .gz: with neither a name in its header (a
    write goes through a temporary one) nor a time, so that the same content gives the same bytes."""
    with open(path, "wb") as raw:
        if path.suffix != ".gz":
            yield raw
            return
        with gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as gz:
            yield cast("IO[bytes]", gz)  # a binary file, which typeshed's GzipFile does not say it is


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


def _read_table_arrow(path: Path, header_line: int, names: list[str], wanted: list[str]) -> F64 | None:
    """pyarrow's multithreaded CSV reader (a dependency), for a plain log; ``None`` for anything else.

    Returns the ``wanted`` columns as the rows of one ``(columns, samples)`` array.

    It takes only what numpy's reader takes and gives the same numbers (both parse floats correctly
    rounded): no quoting, no missing field, no comment after the header. Anything it refuses, or a
    log without pyarrow, goes to numpy's reader, which finds and names the problem.
    """
    try:
        import pyarrow as pa  # noqa: PLC0415 - loaded for a CSV only; without it numpy's reader
        import pyarrow.csv as pa_csv  # noqa: PLC0415
    except ImportError:
        return None
    if "" in names:
        return None
    try:
        table = pa_csv.read_csv(
            path,
            read_options=pa_csv.ReadOptions(skip_rows=header_line, column_names=names),
            parse_options=pa_csv.ParseOptions(quote_char=False),
            convert_options=pa_csv.ConvertOptions(
                column_types={c: pa.float64() for c in wanted}, include_columns=wanted, strings_can_be_null=False
            ),
        )
    except (pa.ArrowException, OSError, ValueError):
        return None
    if table.num_rows == 0 or any(table[c].null_count for c in wanted):
        return None
    # one copy, chunk by chunk, into a row per column (the chunks themselves are views)
    cols = np.empty((len(wanted), table.num_rows))
    for i, name in enumerate(wanted):
        k = 0
        for chunk in table[name].chunks:
            n = len(chunk)
            cols[i, k : k + n] = chunk.to_numpy(zero_copy_only=False)
            k += n
    return cols


def _read_table(path: Path, required: tuple[str, ...]) -> tuple[F64, int, list[str]]:
    """The ``required`` columns of a CSV log as the rows of a ``(columns, samples)`` array; header line; comments."""
    header_line, names, comments = _header(path, required)
    wanted = list(required)
    usecols = [names.index(c) for c in wanted]
    fast = _read_table_arrow(path, header_line, names, wanted)
    if fast is not None:
        return fast, header_line, comments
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
    return np.ascontiguousarray(data.T), header_line, comments


def is_parquet(path: str | Path) -> bool:
    """Whether ``path`` names a Parquet log (``.parquet``)."""
    return Path(path).name.lower().endswith(".parquet")


# the comments of a CSV log, in a Parquet file's key-value metadata (a JSON list of strings)
_PARQUET_COMMENTS = b"mrr.comments"


def _parquet() -> Any:
    try:
        import pyarrow.parquet as pq  # noqa: PLC0415 - loaded for Parquet only
    except ImportError:
        return None
    return pq


def _read_parquet(path: Path, required: tuple[str, ...]) -> tuple[F64, list[str]]:
    """The ``required`` columns of a Parquet log as the rows of a float64 ``(columns, samples)`` array; comments."""
    pq = _parquet()
    if pq is None:
        raise LogFormatError(str(path), None, "reading Parquet needs pyarrow (a dependency): pip install pyarrow")
    try:
        pf = pq.ParquetFile(path)
        names = pf.schema_arrow.names
        missing = [c for c in required if c not in names]
        if missing:
            raise LogFormatError(
                str(path), None, f"lacks column(s) {', '.join(missing)}; it must have {', '.join(required)}"
            )
        table = pf.read(columns=list(required))
        meta = pf.schema_arrow.metadata or {}
    except LogFormatError:
        raise
    except Exception as exc:  # pyarrow raises several kinds for a file that is not Parquet
        raise LogFormatError(str(path), None, f"cannot read as Parquet: {exc}") from None
    if table.num_rows == 0:
        raise LogFormatError(str(path), None, "no data rows")
    cols = np.empty((len(required), table.num_rows))
    for i, name in enumerate(required):
        col = table[name]
        if col.null_count:
            row = int(np.flatnonzero(np.asarray(col.is_null()))[0])
            raise LogFormatError(str(path), None, f"row {row + 1}: column {name!r} is empty")
        try:
            cols[i] = np.asarray(col.to_numpy(), dtype=np.float64)
        except (TypeError, ValueError):
            raise LogFormatError(str(path), None, f"column {name!r} is {col.type}, not numbers") from None
    try:
        comments = [str(c) for c in json.loads(meta.get(_PARQUET_COMMENTS, b"[]"))]
    except (ValueError, TypeError):
        comments = []
    return cols, comments


def _write_parquet(path: Path, columns: dict[str, NDArray[Any]], comments: list[str] | None) -> None:
    """A Parquet log, atomically (through a temporary file renamed into place)."""
    pq = _parquet()
    if pq is None:
        raise LogFormatError(str(path), None, "writing Parquet needs pyarrow (a dependency): pip install pyarrow")
    import pyarrow as pa  # noqa: PLC0415

    table = pa.table(columns).replace_schema_metadata({_PARQUET_COMMENTS: json.dumps(comments or []).encode()})
    # no dictionary encoding: floats rarely repeat, and trying it costs more than the whole write
    _atomic_replace(path, lambda tmp: pq.write_table(table, tmp, compression="snappy", use_dictionary=False))


def _is_mcap(path: Path) -> bool:
    """An MCAP recording, or one ``mrr record`` did not finish (``RUN.mcap.part``)."""
    name = path.name.lower()
    return name.endswith(".mcap") or name.endswith(".mcap.part")


def read_sample_log(path: str | Path, robot: RobotConfig | None = None) -> SampleLog:
    """Parse and validate a sample log: CSV (``.csv``, ``.csv.gz``), Parquet (``.parquet``), MCAP (``.mcap``) or a
    rosbag2 folder.

    An MCAP file's ``/module/<id>/sample`` messages are read by
    :func:`mrr_contract.recording.read_mcap_samples`, with the same checks; a Parquet file needs pyarrow
    (a dependency) and holds the CSV's columns; a rosbag2 log (its folder) is read by
    :func:`mrr_contract.ros2_bags.read_rosbag` with ``robot``'s ``ros2:`` mapping.

    Raises:
        LogFormatError: with the line number (CSV; the row for Parquet) and the reason, for the first problem
            found: a missing column, a field that is not a number, a non-finite value, a module id that is
            not a positive integer, or a module whose times do not increase.
    """
    p = Path(path)
    if p.is_dir():
        from .ros2_bags import is_rosbag, read_rosbag  # noqa: PLC0415 - rosbags loads for bags only

        if not is_rosbag(p):
            raise LogFormatError(str(p), None, "a folder that is not a rosbag2 log (no metadata.yaml in it)")
        if robot is None:
            raise LogFormatError(str(p), None, "a rosbag2 log is read with a robot file's ros2: block: give --robot")
        return read_rosbag(p, robot)
    if _is_mcap(p):
        from .recording import read_mcap_samples  # noqa: PLC0415 - the mcap library loads for MCAP files only

        return read_mcap_samples(p)
    if is_parquet(p):
        data, comments = _read_parquet(p, SAMPLE_COLUMNS)

        def fail(row: int, reason: str) -> LogFormatError:
            return LogFormatError(str(p), None, f"row {row + 1}: {reason}")

    else:
        data, _, comments = _read_table(p, SAMPLE_COLUMNS)

        def fail(row: int, reason: str) -> LogFormatError:
            return LogFormatError(str(p), line_of_row(p, row), reason)

    t, mod, q, qd, tau_cmd, tau_s = data  # the rows of one (columns, samples) array
    finite = np.isfinite(data)
    if not finite.all():
        row = int(np.flatnonzero(~finite.all(axis=0))[0])  # the first bad row, and its first bad column
        col = int(np.flatnonzero(~finite[:, row])[0])
        raise fail(row, f"column {SAMPLE_COLUMNS[col]!r} is {float(data[col, row])!r}; values must be finite")
    bad_mod = (mod < 1) | (mod != np.round(mod)) | (mod > 2**31)
    if bad_mod.any():
        row = int(np.flatnonzero(bad_mod)[0])
        raise fail(row, f"column 'module' is {float(mod[row])!r}; module ids are integers from 1 to 2^31")
    log = SampleLog(str(p), t, mod.astype(np.int64), q, qd, tau_cmd, tau_s, tuple(comments))
    for m, rows in log.module_rows.items():
        dt = np.diff(t[rows])
        if (dt <= 0).any():
            k = int(np.flatnonzero(dt <= 0)[0])
            row, before = row_at(rows, k + 1), row_at(rows, k)
            what = "repeats" if dt[k] == 0 else "goes back from"
            raise fail(row, f"module {m}: t={float(t[row])!r} {what} t={float(t[before])!r} of its previous sample")
    return log


def row_at(rows: slice | NDArray[np.intp], k: int) -> int:
    """The file row of a module's ``k``-th sample, ``rows`` one of :attr:`SampleLog.module_rows`."""
    if isinstance(rows, slice):
        return int(rows.start) + k * int(rows.step)
    return int(rows[k])


def read_residual_log(path: str | Path) -> ResidualLog:
    """Parse a residual log written by :func:`write_residual_log` or :func:`write_residual_table` (CSV or Parquet)."""
    p = Path(path)
    data = _read_parquet(p, RESIDUAL_COLUMNS)[0] if is_parquet(p) else _read_table(p, RESIDUAL_COLUMNS)[0]
    return ResidualLog(str(p), {name: data[j] for j, name in enumerate(RESIDUAL_COLUMNS)})


def _atomic_replace(path: Path, write: Callable[[Path], None]) -> None:
    """``write`` a temporary file in the same folder, renamed to ``path`` when complete (complete file or none)."""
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
        write(tmp_path)
        tmp_path.replace(path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _atomic_write(path: Path, write: Callable[[IO[str]], None]) -> None:
    """Write text through a temporary file in the same folder, renamed into place when complete."""

    def write_text(tmp: Path) -> None:
        with _writing(tmp) as raw, io.TextIOWrapper(raw, encoding="utf-8", newline="") as f:
            write(f)

    _atomic_replace(path, write_text)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place (complete file or none)."""

    def write(f: IO[str]) -> None:
        f.write(text)

    _atomic_write(Path(path), write)


def _log_head(columns: Sequence[str], comments: list[str] | None) -> str:
    """A CSV log's start: its ``#`` comments, then the header."""
    return "".join(f"# {c}\n" for c in comments or []) + ",".join(columns) + "\n"


def _write_lines(path: str | Path, columns: Sequence[str], lines: Sequence[str], comments: list[str] | None) -> None:
    """A log, atomically: ``#`` comments, the header, then the CSV ``lines`` (each with its newline)."""

    def write(f: IO[str]) -> None:
        f.write(_log_head(columns, comments))
        chunk = 65536
        for i in range(0, len(lines), chunk):
            f.write("".join(lines[i : i + chunk]))

    _atomic_write(Path(path), write)


def write_sample_log(path: str | Path, log: SampleLog, comments: list[str] | None = None) -> None:
    """Write a sample log atomically (complete file or none), CSV or Parquet (``.parquet``); ``log.path`` unused."""
    if is_parquet(Path(path)):
        cols = {c: getattr(log, c) for c in SAMPLE_COLUMNS}
        _write_parquet(Path(path), cols, comments)
        return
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


# how each of RESIDUAL_COLUMNS is written to a CSV log: %.{p}g, or %d where p is 0 (the time to 15 digits, the
# module id and the flag as integers, the rest to 9); a compiled writer (module_agent.compiled.residual_csv)
# writes the same text from these
RESIDUAL_PRECISION = (15, 0, 9, 9, 0, 9, 9, 9, 9, 9, 9)
_RESIDUAL_FORMAT = ",".join(f"%.{p}g" if p else "%d" for p in RESIDUAL_PRECISION) + "\n"


def format_residual_rows(rows: Sequence[tuple[float, ...]]) -> list[str]:
    """CSV lines (with newline) of residual rows holding the values of :data:`RESIDUAL_COLUMNS`."""
    return list(map(_RESIDUAL_FORMAT.__mod__, rows))


def format_residual_table(table: F64) -> list[str]:
    """CSV lines of a residual table (a row per column of :data:`RESIDUAL_COLUMNS`, a column per sample): the text
    :func:`format_residual_rows` gives."""
    return list(map(_RESIDUAL_FORMAT.__mod__, map(tuple, table.T.tolist())))


def write_residual_table(
    path: str | Path,
    table: F64,
    comments: list[str] | None = None,
    csv_text: Callable[[F64], Iterable[bytes]] | None = None,
) -> None:
    """Write a residual table atomically: CSV, or Parquet for a ``.parquet`` name.

    Args:
        table: a row per column of :data:`RESIDUAL_COLUMNS`, a column per sample (so each is contiguous).
        csv_text: what writes the table's CSV lines, as UTF-8 pieces in order: for a CSV, instead of
            :func:`format_residual_table`, whose text it must give byte for byte (the compiled writer,
            :func:`module_agent.compiled.residual_csv`).

    Parquet keeps every value's 17 digits (the CSV 9 or 15) and needs pyarrow (a dependency); ``module``
    and ``fault`` are integer columns there.
    """
    p = Path(path)
    if is_parquet(p):
        cols: dict[str, NDArray[Any]] = {name: table[j] for j, name in enumerate(RESIDUAL_COLUMNS)}
        cols["module"] = table[1].astype(np.int64)
        cols["fault"] = table[4].astype(np.int8)
        _write_parquet(p, cols, comments)
        return
    if csv_text is None:
        write_residual_lines(p, format_residual_table(table), comments)
        return
    pieces = csv_text(table)

    def write(tmp: Path) -> None:
        with _writing(tmp) as f:
            f.write(_log_head(RESIDUAL_COLUMNS, comments).encode())
            for piece in pieces:
                f.write(piece)

    _atomic_replace(p, write)


def write_residual_lines(path: str | Path, lines: Sequence[str], comments: list[str] | None = None) -> None:
    """Write a residual log atomically from lines made by :func:`format_residual_rows`."""
    _write_lines(path, RESIDUAL_COLUMNS, lines, comments)


def write_residual_log(path: str | Path, rows: Sequence[tuple[float, ...]], comments: list[str] | None = None) -> None:
    """Write a residual log atomically, CSV or Parquet by its name; each row holds :data:`RESIDUAL_COLUMNS`."""
    if is_parquet(path):
        table = np.asarray(rows, dtype=np.float64).reshape(-1, len(RESIDUAL_COLUMNS)).T
        write_residual_table(path, np.ascontiguousarray(table), comments)
        return
    write_residual_lines(path, format_residual_rows(rows), comments)
