"""A one-pass reader for the strictly formed samples CSV elltio writes.

:func:`read_plain_csv` parses the common case of ``samples.csv`` (and of a bare
samples CSV) in one numba pass over the file's bytes: a header of plain column
names, then rows of exactly as many comma-separated plain decimal numbers
(optional sign, digits, optional ``.`` and fraction, optional exponent), lines
ending in ``\\n`` or ``\\r\\n``, the last newline optional.

Each number is converted exactly by Clinger's fast path: when its digits form an
integer ``m < 2**53`` and its decimal exponent ``e`` has ``|e| <= 22``, both ``m``
and ``10**|e|`` are exact doubles and one IEEE multiply (or divide) rounds
``m * 10**e`` correctly: the double Python's ``float()`` gives, and pandas' C
parser too. Every number ``%.9g`` writes from 1e-14 to 1e22 in magnitude (and
zero) is inside it. Anything outside (more digits, ``nan``/``inf``, quotes,
spaces, empty fields, a wrong number of fields, blank lines, a byte-order mark, a
column name that is not a plain identifier or is given twice, more rows than the
caller allows) gives ``None``: the caller then reads the file with pandas, whose
careful messages name the defect.

Values match pandas' column types too: a column whose every field is an integer
literal is an integer column there, where ``-0`` is ``0``; so it is here.

Speed: eight fraction digits are read at once as one 64-bit word (the
"eight digits in a word" technique of fast float parsers) when they are all
digits, the byte loop does the rest. The kernel is compiled with
``cache=True``: the first process compiles it once (about two seconds), later
ones load it from disk (milliseconds).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
from numba import njit

#: A header this reader accepts: plain identifiers, comma-separated.
_HEADER = re.compile(rb"[A-Za-z_][A-Za-z0-9_]*(?:,[A-Za-z_][A-Za-z0-9_]*)*")
_HEADER_MAX_BYTES = 4096
_POW10 = np.array([10.0**k for k in range(23)])  # each exact in binary64
_MANT_MAX = 1 << 53
_ZEROS = np.uint64(0x3030303030303030)  # '0' in every byte
_LOW7 = np.uint64(0x7F7F7F7F7F7F7F7F)
_TEN_UP = np.uint64(0x7676767676767676)  # (byte & 0x7F) + 0x76 >= 0x80 iff byte & 0x7F >= 10
_HIGH = np.uint64(0x8080808080808080)
#: Kernel status: 0 parsed; any other value means "read it the careful way".
OK, NOT_PLAIN, TOO_MANY_ROWS = 0, 1, 2


@njit(cache=True, inline="always")
def _u(i):
    """An index as unsigned: numba then skips the negative-index wraparound of every access."""
    return np.uint64(i)


@njit(cache=True, inline="always")
def _eight_digits(x):
    """The number written by 8 digit bytes ``x`` (each already minus ``'0'``), first byte first."""
    x = (x * np.uint64(10)) + (x >> np.uint64(8))
    lo = (x & np.uint64(0x000000FF000000FF)) * np.uint64(100 + (1000000 << 32))
    hi = ((x >> np.uint64(16)) & np.uint64(0x000000FF000000FF)) * np.uint64(1 + (10000 << 32))
    return np.int64((lo + hi) >> np.uint64(32))


@njit(cache=True, inline="always")
def _digit_run(buf, i, mant):
    """Read the digits at ``i`` one by one into ``mant``; the position after them and the new ``mant``."""
    while True:
        d = np.int64(buf[_u(i)]) - 48
        if d < 0 or d > 9:
            return i, mant
        mant = mant * 10 + d
        i += 1


@njit(cache=True, inline="always")
def _fraction(buf, words, i, mant):
    """Like :func:`_digit_run`, eight digits at once first when there are eight."""
    x = words[_u(i)] ^ _ZEROS  # the 8 bytes from i on
    if ((x | ((x & _LOW7) + _TEN_UP)) & _HIGH) == 0:
        return _digit_run(buf, i + 8, mant * 100000000 + _eight_digits(x))
    return _digit_run(buf, i, mant)


@njit(cache=True, inline="always")
def _exponent(buf, i):
    """An exponent's value after ``e``/``E`` at ``i``, and the position after it (-1: no digits)."""
    eneg = buf[_u(i)] == 45
    i += np.int64(eneg or buf[_u(i)] == 43)
    e = 0
    first = i
    while 48 <= buf[_u(i)] <= 57:
        e = min(e * 10 + np.int64(buf[_u(i)]) - 48, 9999)  # larger is outside the fast path anyway
        i += 1
    if i == first:
        return 0, -1
    return (-e if eneg else e), i


@njit(cache=True)
def _parse(buf, words, n, start, out, intcol, pow10):
    """Parse rows of ``out.shape[0]`` plain numbers from ``buf[start:n]`` into ``out[:, :rows]``.

    ``buf`` holds zero bytes from ``n`` on (at least 16); ``words[i]`` is its 8 bytes
    from byte ``i`` on (:func:`_words`). Returns ``(status, rows)``; ``intcol[j]`` ends
    true when every field of column ``j`` was an integer literal.
    """
    ncols, cap = out.shape
    i = start
    row = 0
    while i < n:
        if row >= cap:
            return TOO_MANY_ROWS, row
        for j in range(ncols):
            c = buf[_u(i)]
            neg = c == 45
            i += np.int64(neg or c == 43)
            first = i
            i, mant = _digit_run(buf, i, np.int64(0))
            digits = i - first
            exp10 = 0
            if buf[_u(i)] == 46:  # '.'
                intcol[_u(j)] = False
                i += 1
                frac = i
                i, mant = _fraction(buf, words, i, mant)
                exp10 = frac - i
                digits -= exp10
            if digits == 0 or digits > 18:
                return NOT_PLAIN, row
            if (buf[_u(i)] | 32) == 101:  # 'e' 'E'
                intcol[_u(j)] = False
                e, i = _exponent(buf, i + 1)
                if i < 0:
                    return NOT_PLAIN, row
                exp10 += e
            value = float(mant)
            if mant != 0:
                if mant >= _MANT_MAX or exp10 > 22 or exp10 < -22:
                    return NOT_PLAIN, row
                value = value * pow10[_u(exp10)] if exp10 >= 0 else value / pow10[_u(-exp10)]
            value = -value if neg else value
            out[_u(j), _u(row)] = value
            c = buf[_u(i)]
            if j < ncols - 1:
                if c != 44:  # ','
                    return NOT_PLAIN, row
                i += 1
            elif i < n:
                i += np.int64(c == 13)  # '\r' only as part of '\r\n'
                if buf[_u(i)] != 10:
                    return NOT_PLAIN, row
                i += 1
        row += 1
    return OK, row


def read_padded(path: Path, max_bytes: int) -> tuple[np.ndarray, int] | None:
    """A file's bytes followed by at least 16 zero bytes, and its length; ``None`` above ``max_bytes``.

    Raises
    ------
    OSError
        As :func:`open` does (``FileNotFoundError``...).
    """
    with open(path, "rb", buffering=0) as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > max_bytes:
            return None
        buf = np.empty((size >> 3) + 3, dtype=np.uint64).view(np.uint8)
        n = 0
        view = memoryview(buf)
        while n < size and (got := fh.readinto(view[n:size])):
            n += got
        if n == size and fh.readinto(view[n:n + 1]):
            return None  # the file grew while being read: let the careful path read it
    buf[n:] = 0
    return buf, n


def _words(buf: np.ndarray) -> np.ndarray:
    """Element ``i``: the 8 bytes of ``buf`` from byte ``i`` on, as a little-endian ``uint64``."""
    return np.ndarray((buf.size - 7,), dtype="<u8", buffer=buf, strides=(1,))


def header_names(head: bytes) -> tuple[list[str], int] | None:
    """The column names of a plain header line and the offset of the first row, or ``None``."""
    end = head.find(b"\n")
    if end < 0:
        return None
    line = head[:end - 1] if head[end - 1:end] == b"\r" else head[:end]
    if _HEADER.fullmatch(line) is None:
        return None
    names = line.decode("ascii").split(",")
    if len(set(names)) != len(names):
        return None
    return names, end + 1


def read_plain_csv(buf: np.ndarray, n: int, max_rows: int) -> dict[str, np.ndarray] | None:
    """The columns of a strictly formed samples CSV, or ``None`` to read it the careful way.

    Parameters
    ----------
    buf, n
        The file as :func:`read_padded` gives it.
    max_rows
        More rows than this give ``None`` (the caller refuses them with its own message).

    Returns
    -------
    dict or None
        Column name -> float64 values (finite; read-only views, as pandas gives them)
        in the file's order, at least one row; ``None`` when any part of the file is
        outside the plain form (see the module's docstring).
    """
    head = header_names(buf[:min(n, _HEADER_MAX_BYTES)].tobytes())
    if head is None:
        return None
    names, start = head
    ncols = len(names)
    cap = min(max_rows, (n - start) // (2 * ncols - 1) + 1)  # a row takes >= 2 ncols - 1 bytes
    out = np.empty((ncols, max(cap, 0)))
    intcol = np.ones(ncols, dtype=np.bool_)
    status, rows = _parse(buf, _words(buf), n, start, out, intcol, _POW10)
    if status != OK or rows == 0:
        return None
    out = out[:, :rows]
    if intcol.any():
        out[intcol] += 0.0  # an integer column: -0 is 0, as in pandas
    out.flags.writeable = False
    return {name: out[j] for j, name in enumerate(names)}
