"""Sample and residual logs: parsing, precise errors, atomic writes."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from mrr_contract import logs
from mrr_contract.errors import LogFormatError
from mrr_contract.logs import (
    RESIDUAL_COLUMNS,
    SampleLog,
    _atomic_write,
    read_residual_log,
    read_sample_log,
    write_residual_log,
    write_residual_table,
    write_sample_log,
)

GOOD = """# a comment
t,module,q,qd,tau_cmd,tau_s
0.000,1,0.1,0.2,0.01,0.3
0.000,2,0.1,0.2,0.01,0.3
0.001,1,0.1,0.2,0.01,0.3
0.001,2,0.1,0.2,0.01,0.3
"""

# (log text, line reported, words of the reason); the header is line 2 of GOOD
BAD_LOGS = [
    (GOOD.replace("0.001,1,0.1,0.2", "0.001,1,abc,0.2"), 5, "column 'q': 'abc' is not a number"),
    (GOOD.replace("0.001,2,0.1,0.2,0.01,0.3", "0.001,2,0.1,0.2"), 6, "4 fields, the header has 6"),
    (GOOD.replace("0.001,1,0.1,0.2,0.01", "0.001,1,0.1,nan,0.01"), 5, "'qd' is nan; values must be finite"),
    (GOOD.replace("0.001,2,0.1,0.2,0.01,0.3", "0.001,2,0.1,0.2,0.01,inf"), 6, "'tau_s' is inf"),
    (GOOD.replace("0.001,1,", "0.001,1.5,"), 5, "module ids are integers from 1 to 2^31"),
    (GOOD.replace("0.001,2,", "0.001,0,"), 6, "module ids are integers from 1 to 2^31"),
    (GOOD.replace("0.001,1,", "0.000,1,"), 5, "module 1: t=0.0 repeats t=0.0"),
    (GOOD.replace("0.001,2,", "-0.5,2,"), 6, "module 2: t=-0.5 goes back from t=0.0"),
    (GOOD.replace("t,module,q,qd,tau_cmd,tau_s", "t,module,q,qd,tau_s"), 2, "lacks column(s) tau_cmd"),
    (GOOD.replace("t,module,q,qd,tau_cmd,tau_s", "t,module,q,qd,tau_cmd,tau_s,q"), 2, "repeats column(s) q"),
    ("# only a comment\n", None, "no header line"),
    (GOOD.replace("0.001,2,0.1,0.2", "0.001,2,1_0,0.2"), 6, "column 'q': '1_0' is not a number"),
    (GOOD.replace("0.001,2,0.1,0.2", "bad line\n0.001,2,0.1,0.2"), 6, "1 fields, the header has 6"),
    # a row the fast reader accepts (an extra field, an inline comment) is not blamed for a later one
    (
        GOOD.replace("0.000,2,0.1,0.2,0.01,0.3", "0.000,2,0.1,0.2,0.01,0.3,7 # extra").replace(
            "0.001,2,0.1", "0.001,2,x"
        ),
        6,
        "'x' is not a number",
    ),
    ("t,module,q,qd,tau_cmd,tau_s\n", None, "no data rows"),
    # the order checked where the modules take turns up to a round left unfinished, and where they do not
    (GOOD + "0.001,1,0.1,0.2,0.01,0.3\n", 7, "module 1: t=0.001 repeats t=0.001"),
    ("t,module,q,qd,tau_cmd,tau_s\n0,1,0,0,0,0\n0.001,1,0,0,0,0\n0,2,0,0,0,0\n0.001,1,0,0,0,0\n", 5, "t=0.001 repeats"),
]


@pytest.fixture(params=["pyarrow", "numpy"])
def reader(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Each test of reading twice: with pyarrow's reader (a dependency) first, and with numpy's alone."""
    if request.param == "pyarrow":
        pytest.importorskip("pyarrow")
    else:
        monkeypatch.setattr(logs, "_read_table_arrow", lambda *args: None)
    return str(request.param)


@pytest.mark.parametrize(("text", "line", "reason"), BAD_LOGS)
def test_malformed_log_names_line_and_reason(
    tmp_path: Path, text: str, line: int | None, reason: str, reader: str
) -> None:
    path = tmp_path / "log.csv"
    path.write_text(text)
    with pytest.raises(LogFormatError) as info:
        read_sample_log(path)
    assert info.value.line == line
    assert reason in info.value.reason, info.value.reason
    assert str(path) in str(info.value)


def test_bad_bytes_late_in_the_file_are_pinned_to_their_line(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    body = "t,module,q,qd,tau_cmd,tau_s\n" + "".join(f"{k * 1e-3},1,0,0,0,0\n" for k in range(2000))
    path.write_bytes(body.encode() + b"0.5,1,0,\xff,0,0\n")
    with pytest.raises(LogFormatError) as info:
        read_sample_log(path)
    assert info.value.line == 2002 and "not UTF-8" in info.value.reason


def test_truncated_gzip_is_an_error_not_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "log.csv.gz"
    body = "t,module,q,qd,tau_cmd,tau_s\n" + "".join(f"{k * 1e-3},1,0,0,0,0\n" for k in range(5000))
    data = gzip.compress(body.encode())
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogFormatError, match="truncated or corrupt"):
        read_sample_log(path)


def test_byte_order_mark_is_skipped(tmp_path: Path, reader: str) -> None:
    path = tmp_path / "log.csv"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    assert len(read_sample_log(path)) == 4


def test_good_log_parses_with_extra_columns_in_any_order(tmp_path: Path, reader: str) -> None:
    path = tmp_path / "log.csv"
    path.write_text("tau_s,current,t,module,q,qd,tau_cmd\n0.3,9,0.0,1,0.1,0.2,0.01\n0.4,9,0.001,1,0.1,0.25,0.02\n")
    log = read_sample_log(path)
    assert log.module_ids == [1]
    np.testing.assert_array_equal(log.tau_s, [0.3, 0.4])
    np.testing.assert_array_equal(log.qd, [0.2, 0.25])


def test_binary_file_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "log.csv"
    path.write_bytes(b"\xff\xfe\x00\x01garbage")
    with pytest.raises(LogFormatError, match="not UTF-8 text"):
        read_sample_log(path)


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz", ".parquet"])
def test_sample_log_round_trip(tmp_path: Path, suffix: str, reader: str) -> None:
    if suffix == ".parquet":
        pytest.importorskip("pyarrow")
    rng = np.random.default_rng(0)
    n = 50
    log = SampleLog(
        "<mem>",
        t=np.repeat(np.arange(n // 2) * 1e-3, 2),
        module=np.tile([1, 2], n // 2),
        q=rng.normal(size=n),
        qd=rng.normal(size=n),
        tau_cmd=rng.normal(size=n) * 1e-2,
        tau_s=rng.normal(size=n),
    )
    path = tmp_path / f"log{suffix}"
    write_sample_log(path, log, comments=["made in a test"])
    if suffix.endswith(".gz"):
        with gzip.open(path) as f:
            assert f.read(2)  # really gzip
    back = read_sample_log(path)
    assert back.comments == ("made in a test",)
    for name in ("t", "q", "qd", "tau_cmd", "tau_s"):
        # written with 12-15 significant digits in a CSV, every digit in Parquet
        np.testing.assert_allclose(getattr(back, name), getattr(log, name), rtol=0.0 if suffix == ".parquet" else 1e-11)
    np.testing.assert_array_equal(back.module, log.module)


def test_residual_log_round_trip_and_no_partial_file(tmp_path: Path) -> None:
    rows = [(0.001 * k, 1, 1e-3, 2e-3, k % 2, 0.01, 0.011, 0.12, 0.015, 0.0152, 100.0) for k in range(10)]
    path = tmp_path / "res.csv"
    write_residual_log(path, rows)
    back = read_residual_log(path)
    assert list(back.columns) == list(RESIDUAL_COLUMNS)
    np.testing.assert_array_equal(back["fault"], [k % 2 for k in range(10)])

    class BoomError(Exception):
        pass

    def half_then_fail(f) -> None:
        f.write("t,module\n0,1\n")
        raise BoomError

    # a writer failing half-way leaves neither the target nor a temporary file, and an existing
    # target keeps its old content
    target = tmp_path / "never.csv"
    with pytest.raises(BoomError):
        _atomic_write(target, half_then_fail)
    assert not target.exists()
    with pytest.raises(BoomError):
        _atomic_write(path, half_then_fail)
    assert read_residual_log(path)["t"].size == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res.csv"]


# the layouts a CSV log comes in: the two readers must give the same numbers
READABLE = {
    "plain": GOOD,
    "blank lines around the header": "\n# c\n\n" + GOOD.replace("# a comment\n", "") + "\n\n",
    "CRLF": GOOD.replace("\n", "\r\n"),
    "extra columns": GOOD.replace("tau_s\n", "tau_s,extra\n").replace("0.3\n", "0.3,7\n"),
    "inline comment": GOOD.replace("0.001,2,0.1,0.2,0.01,0.3", "0.001,2,0.1,0.2,0.01,0.3 # late"),
    "spaces": GOOD.replace("0.001,1,0.1,0.2", "0.001, 1, 0.1 ,0.2"),
    "exponents and signs": GOOD.replace("0.001,1,0.1,0.2", "1e-3,1,+1.0E-1,.2"),
    "no final newline": GOOD.rstrip("\n"),
}


@pytest.mark.parametrize("layout", sorted(READABLE))
def test_both_readers_give_the_same_numbers(tmp_path: Path, layout: str) -> None:
    pytest.importorskip("pyarrow")
    path = tmp_path / "log.csv"
    path.write_bytes(READABLE[layout].encode())
    fast = read_sample_log(path)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(logs, "_read_table_arrow", lambda *args: None)
        slow = read_sample_log(path)
    for name in ("t", "module", "q", "qd", "tau_cmd", "tau_s"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert fast.comments == slow.comments


def test_quoted_fields_go_to_numpy_which_refuses_them(tmp_path: Path) -> None:
    # pyarrow would unquote "0.1"; numpy's reader does not, so the fast reader must not take it either
    pytest.importorskip("pyarrow")
    path = tmp_path / "log.csv"
    path.write_text(GOOD.replace("0.001,1,0.1,0.2", '0.001,1,"0.1",0.2'))
    assert logs._read_table_arrow(path, 2, list(logs.SAMPLE_COLUMNS), list(logs.SAMPLE_COLUMNS)) is None
    with pytest.raises(LogFormatError) as info:
        read_sample_log(path)
    assert info.value.line == 5 and "is not a number" in info.value.reason


def test_the_fast_reader_takes_a_plain_log(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    path = tmp_path / "log.csv.gz"
    path.write_bytes(gzip.compress(GOOD.encode()))
    data = logs._read_table_arrow(path, 2, list(logs.SAMPLE_COLUMNS), list(logs.SAMPLE_COLUMNS))
    assert data is not None and data.shape == (6, 4)  # a row per column


def test_parquet_logs_round_trip_and_name_their_problems(tmp_path: Path) -> None:
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    # a row per column, a column per sample
    table = np.vstack([np.arange(6) * 1e-3, np.ones(6), *(np.full(6, 0.1 * k) for k in range(9))])
    table[4] = 0.0
    table[4, 3] = 1.0
    path = tmp_path / "res.parquet"
    write_residual_table(path, table, comments=["from a test"])
    back = read_residual_log(path)
    for j, name in enumerate(RESIDUAL_COLUMNS):
        np.testing.assert_array_equal(back[name], table[j])
    schema = pq.read_schema(path)
    assert str(schema.field("module").type) == "int64" and str(schema.field("fault").type) == "int8"
    # rows through write_residual_log too
    write_residual_log(tmp_path / "rows.parquet", [tuple(r) for r in table.T.tolist()])
    np.testing.assert_array_equal(read_residual_log(tmp_path / "rows.parquet")["e"], table[2])

    def sample_file(name: str, **cols: object) -> Path:
        base = {"t": [0.0, 1e-3], "module": [1, 1], "q": [0.0, 0.0], "qd": [0.1, 0.2], "tau_cmd": [0.0, 0.0]}
        base["tau_s"] = [0.0, 0.0]
        base.update(cols)
        p = tmp_path / name
        pq.write_table(pa.table({k: v for k, v in base.items() if v is not None}), p)
        return p

    assert len(read_sample_log(sample_file("ok.parquet"))) == 2
    cases = [
        (sample_file("nocol.parquet", tau_s=None), "lacks column(s) tau_s"),
        (sample_file("null.parquet", qd=[0.1, None]), "row 2: column 'qd' is empty"),
        (sample_file("nan.parquet", qd=[0.1, float("nan")]), "row 2: column 'qd' is nan"),
        (sample_file("back.parquet", t=[1e-3, 0.0]), "row 2: module 1: t=0.0 goes back from t=0.001"),
        (sample_file("text.parquet", q=["a", "b"]), "column 'q' is string, not numbers"),
    ]
    not_parquet = tmp_path / "junk.parquet"
    not_parquet.write_text("t,module\n")
    cases.append((not_parquet, "cannot read as Parquet"))
    for p, reason in cases:
        with pytest.raises(LogFormatError) as info:
            read_sample_log(p)
        assert reason in str(info.value) and str(p) in str(info.value), str(info.value)


def test_parquet_without_pyarrow_says_what_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(logs, "_parquet", lambda: None)
    with pytest.raises(LogFormatError, match=r"needs pyarrow \(a dependency\): pip install pyarrow"):
        read_sample_log(tmp_path / "log.parquet")
    with pytest.raises(LogFormatError, match="writing Parquet needs pyarrow"):
        write_residual_table(tmp_path / "res.parquet", np.zeros((len(RESIDUAL_COLUMNS), 1)))
    assert not (tmp_path / "res.parquet").exists()


# (module column, whether each module's rows come as a slice: the modules take turns)
MODULE_ORDERS = [
    ([1, 2, 1, 2], True),
    ([1, 2, 1, 2, 1], True),  # a last round unfinished
    ([2, 1, 2, 1], True),
    ([3, 1, 2, 3, 1, 2, 3], True),
    ([1], True),
    ([1, 2, 3], True),
    ([1, 1, 2, 2], False),
    ([1, 2, 2, 1], False),
    ([1, 2, 1, 3], False),
    ([1, 2, 1, 2, 2], False),
    ([], False),
]


@pytest.mark.parametrize(("modules", "turns"), MODULE_ORDERS)
def test_each_modules_rows_are_its_rows_in_order(modules: list[int], turns: bool) -> None:
    module = np.array(modules, dtype=np.int64)
    zeros = np.zeros(module.size)
    log = SampleLog("<test>", zeros, module, zeros, zeros, zeros, zeros)
    assert list(log.module_rows) == sorted(set(modules)) == log.module_ids
    for m, rows in log.module_rows.items():
        assert isinstance(rows, slice) == turns
        np.testing.assert_array_equal(np.arange(module.size)[rows], np.flatnonzero(module == m))
        assert [logs.row_at(rows, k) for k in range(module.tolist().count(m))] == np.flatnonzero(module == m).tolist()
