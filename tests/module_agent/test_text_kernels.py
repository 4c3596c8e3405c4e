"""The compiled CSV writer (``module_agent._text_kernels``, through ``compiled.residual_csv``) writes a residual
table byte for byte as Python's ``%`` does (``mrr_contract.logs.format_residual_table``).

Skipped where numba is not installed; ``./run test`` installs it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from module_agent import compiled
from mrr_contract.logs import RESIDUAL_COLUMNS, RESIDUAL_PRECISION, format_residual_table

pytest.importorskip("numba")

_FIELDS = len(RESIDUAL_COLUMNS)
_FLOAT_FIELDS = [j for j, p in enumerate(RESIDUAL_PRECISION) if p]


def compiled_text(table: np.ndarray) -> str:
    return b"".join(compiled.residual_csv(table)).decode()


def python_text(table: np.ndarray) -> str:
    return "".join(format_residual_table(table))


def table_of(values: list[float], module: float = 1.0, fault: float = 0.0) -> np.ndarray:
    """Every float field of each row holds one of ``values`` (the time too, written to 15 digits)."""
    table = np.empty((_FIELDS, len(values)))
    for j in _FLOAT_FIELDS:
        table[j] = values
    table[1], table[4] = module, fault
    return table


# values where %g's choices change: its two notations, trailing zeros, carries into a new power of ten, exact ties
# (which printf rounds to even), the signed zero, the non-finite ones, and ranges the kernel leaves to Python
EDGES = [
    0.0, -0.0, math.inf, -math.inf, math.nan, 1.0, -1.0, 10.0, 0.1, 0.5, 1e-4, 9.9999e-5, 1e-5, 1.5e-5,
    123456789.0, 1234567890.0, 999999999.0, 999999999.5, 999999999.4999999, 9.999999995, 9.9999999949999,
    0.0009765625, 2.5, 0.125, 1e15, 1e16, 123456789012345.0, 1234567890123456.0, 99999999999999.95,
    1e-40, 1e40, 9.99e-41, 1.01e40, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 3.0e-300, 1e100,
    0.30000000000000004, 2.0 / 3.0, -2.0 / 3.0, 1e22, 1e23, 4.35e-5, 12.345, 300.001, 299.999999999999,
]  # fmt: skip


@pytest.mark.parametrize("value", EDGES, ids=repr)
def test_an_edge_value_is_written_as_percent_g_writes_it(value: float) -> None:
    table = table_of([value])
    assert compiled_text(table) == python_text(table)


@pytest.mark.parametrize(
    ("module", "fault"), [(1.0, 0.0), (64.0, 1.0), (2.0**31, 1.0), (1.5, 0.0), (-3.0, 0.0), (2.0**60, 0.0)]
)
def test_the_integer_fields_are_written_as_percent_d_writes_them(module: float, fault: float) -> None:
    # a module id that is not an integer, or one past 2**53, the kernel leaves to Python's %d (which truncates)
    table = table_of([0.25, 1e-3], module=module, fault=fault)
    assert compiled_text(table) == python_text(table)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=1, max_size=40))
def test_any_double_is_written_as_percent_g_writes_it(values: list[float]) -> None:
    table = table_of(values)
    assert compiled_text(table) == python_text(table)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(min_value=-(10**15), max_value=10**15), min_size=1, max_size=20),
    st.integers(min_value=-25, max_value=15),
)
def test_decimal_values_near_their_rounding_are_written_as_percent_g_writes_them(
    digits: list[int], exponent: int
) -> None:
    # values with many decimal digits (ties and near-ties for 9 and 15 digits among them): the rounding must be exact
    values = [d * 10.0**exponent for d in digits] + [float(f"{d}5e{exponent}") for d in digits]
    table = table_of(values)
    assert compiled_text(table) == python_text(table)


def test_many_rows_over_several_blocks_with_lines_left_to_python(monkeypatch) -> None:
    # blocks of 1000 rows formatted on threads, in order; rows the kernel is unsure of (ties, tiny values) in several
    # blocks, at a block's first and last row too, each written by Python in its place
    monkeypatch.setattr(compiled, "_CSV_BLOCK", 1000)
    rng = np.random.default_rng(5)
    n = 7_500
    table = np.empty((_FIELDS, n))
    table[0] = np.cumsum(rng.uniform(0.0, 2e-3, n))
    table[1] = rng.integers(1, 65, n)
    table[4] = rng.integers(0, 2, n)
    for j in _FLOAT_FIELDS[1:]:
        table[j] = rng.standard_normal(n) * 10.0 ** rng.integers(-9, 6, n)
    for row in (0, 999, 1000, 4321, n - 1):
        table[2, row] = 999999999.5  # an exact tie at 9 digits
    table[9, 2500] = 1e-300
    assert compiled_text(table) == python_text(table)


def test_a_table_of_the_wrong_shape_is_refused() -> None:
    with pytest.raises(ValueError, match="a residual table has 11 rows"):
        list(compiled.residual_csv(np.zeros((10, 3))))
