"""The one-pass samples CSV reader: exact doubles, or a refusal that hands the file to pandas."""

import io
import math
import struct

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elltio.capture.fastcsv import read_padded, read_plain_csv

FORMATS = ["%.9g", "%.17g", "%r", "%.3f", "%.12e", "%d"]


def _parse(tmp_path, text, max_rows=10**6, name="s.csv"):
    path = tmp_path / name
    path.write_bytes(text.encode() if isinstance(text, str) else text)
    buf, n = read_padded(path, 1 << 20)
    return read_plain_csv(buf, n, max_rows)


def _bits(values):
    return [struct.pack("<d", float(v)) for v in values]


def _field(value, fmt):
    return str(int(value)) if fmt == "%d" else (repr(value) if fmt == "%r" else fmt % value)


def _inside(value, fmt):
    """Fields that are always inside the fast path: %.9g of everyday magnitudes, small integers."""
    if fmt == "%d":
        return abs(int(value)) < 2**53
    return fmt == "%.9g" and (value == 0 or 1e-14 <= abs(value) <= 1e22)


doubles = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(min_value=-10, max_value=10),
    st.integers(-(2**60), 2**60).map(float),
    st.builds(lambda m, e: m * 10.0**e, st.integers(-999999, 999999), st.integers(-30, 30)),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(doubles, st.sampled_from(FORMATS)), min_size=1, max_size=40),
       st.sampled_from(["\n", "\r\n"]), st.booleans())
def test_every_parsed_double_is_pythons_float_and_pandas_of_its_field(tmp_path, cells, newline, final):
    """Random doubles printed many ways: the pass gives float(field) bit for bit, or hands over."""
    fields = [_field(v, fmt) for v, fmt in cells if fmt != "%d" or abs(v) < 1e18]
    if not fields:
        return
    text = "a" + newline + newline.join(fields) + (newline if final else "")
    got = _parse(tmp_path, text)
    expected = [float(f) for f in fields]
    if all(_inside(v, fmt) for v, fmt in cells):
        assert got is not None, text
    if got is None:
        return
    columns = got
    assert _bits(columns["a"]) == _bits(expected if any(c in f for f in fields for c in ".eE")
                                         else [x + 0.0 for x in expected])
    frame = pd.read_csv(io.StringIO(text))
    assert _bits(columns["a"]) == _bits(frame["a"].to_numpy(dtype=float))


@given(st.lists(st.floats(-math.pi, math.pi).filter(lambda v: v == 0 or abs(v) > 1e-12), min_size=4, max_size=40))
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_written_table_reads_back_as_pandas_reads_it(tmp_path, values):
    frame = pd.DataFrame({"t_s": np.arange(len(values)) * 0.01, "knee_rad": values,
                          "ankle_rad": values[::-1]})
    text = frame.to_csv(index=False, float_format="%.9g")
    columns = _parse(tmp_path, text)
    back = pd.read_csv(io.StringIO(text))
    for name in back.columns:
        assert _bits(columns[name]) == _bits(back[name].to_numpy(dtype=float))


def test_integer_columns_are_as_pandas_makes_them_negative_zero_included(tmp_path):
    columns = _parse(tmp_path, "t_s,a,b\n0,-0,-0\n1,2,-0.0\n2,-3,1e0\n")
    assert _bits(columns["a"]) == _bits([0.0, 2.0, -3.0])
    assert _bits(columns["b"]) == _bits([-0.0, -0.0, 1.0])
    assert list(columns) == ["t_s", "a", "b"]
    assert not columns["a"].flags.writeable


@pytest.mark.parametrize("text", ["t_s,x\r\n0,1\r\n1,1", "t_s,x\r\n0,1\r\n1,1\r\n", "t_s,x\n0,1\n1,1"])
def test_crlf_and_a_missing_final_newline_are_plain(tmp_path, text):
    columns = _parse(tmp_path, text)
    assert _bits(columns["t_s"]) == _bits([0.0, 1.0]) and _bits(columns["x"]) == _bits([1.0, 1.0])


@pytest.mark.parametrize("text", [
    "", "t_s,x\n", "t_s,x", "t_s,x\n0,nan\n", "t_s,x\n0,inf\n", "t_s,x\n0,-inf\n", 't_s,x\n0,"1"\n',
    "t_s,x\n0, 1\n", "t_s,x\n0,1 \n", "t_s,x\n0,\n", "t_s,x\n0\n", "t_s,x\n0,1,2\n", "t_s,x\n0,1\n\n",
    "t_s,x\n0,1\n\n1,2\n", "\ufefft_s,x\n0,1\n", "t_s,t_s\n0,1\n", "t_s, x\n0,1\n", "t_s,x,\n0,1,\n",
    "t_s,x\r0,1\r", "t_s,x\n0,1\r\r\n", "t_s,x\n0,12345678901234567890\n", "t_s,x\n0,1e400\n",
    "t_s,x\n0,1e23\n", "t_s,x\n0,9007199254740993\n", "t_s,x\n0,1e\n", "t_s,x\n0,.\n", "t_s,x\n0,-\n",
    "t_s,x\n0,+\n", "t_s,x\n0,1.2.3\n", "t_s,x\n0,0x10\n", "t_s,x\n0,1_0\n", "t_s,x\n0,1\x00\n",
    "t_s,x\n0,1;2\n", "t_s,kné\n0,1\n", "t_s,x\n0,0.00000000000000000001\n", "t_s,x\n0,1\n1,2,\n",
])
def test_anything_outside_the_plain_form_is_handed_over(tmp_path, text):
    assert _parse(tmp_path, text) is None


def test_more_rows_than_allowed_are_handed_over(tmp_path):
    text = "t_s,x\n" + "".join(f"{i},0\n" for i in range(11))
    assert _parse(tmp_path, text, max_rows=11) is not None
    assert _parse(tmp_path, text, max_rows=10) is None


def test_a_file_above_the_size_bound_is_not_read(tmp_path):
    path = tmp_path / "big.csv"
    path.write_text("t_s,x\n0,1\n")
    assert read_padded(path, 9) is None
    buf, n = read_padded(path, 10)
    assert n == 10 and buf[:n].tobytes() == b"t_s,x\n0,1\n" and not buf[n:].any() and buf.size - n >= 16


def test_fields_at_every_alignment_and_length_match_float(tmp_path):
    """The eight-digits-at-once read sits at every offset of a 64-bit word."""
    fields = [f"{'-' if k % 3 else ''}{k % 7}.{'1234567890123'[:k % 14]}" for k in range(200)]
    fields = [f if not f.endswith(".") else f + "5" for f in fields]
    text = "x\n" + "\n".join(fields)
    columns = _parse(tmp_path, text)
    assert _bits(columns["x"]) == _bits([float(f) for f in fields])
