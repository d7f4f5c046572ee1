"""The firmware's integer interpolation: tabulated Hermite weights, shifts, no division.

The formulas are stated once, in :mod:`elltio.export.firmware.tables`; this module holds
the arithmetic (vectorised over ticks) and the weights ``trajectory.c`` embeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import numpy as np

from elltio.export.errors import InputError

LONG_MAX = 2**31 - 1
#: Fraction bits of the position weight W01 and of the linear weight WL.
F1, FL = 14, 15
#: Highest slope-weight precision tried (the one used is the largest that fits 16 bits).
F2_MAX = 30
#: Most control ticks per table sample (the weights take 8 bytes of flash per tick).
MAX_DECIMATION = 1024


@dataclass(frozen=True)
class Weights:
    """The Hermite and linear weights at each phase j = 0..D-1 of one (table rate, D)."""

    f2: int
    w01: tuple[int, ...]
    w10: tuple[int, ...]
    w11: tuple[int, ...]
    wl: tuple[int, ...]

    @property
    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(w01, w10, w11, wl) as int64 arrays."""
        return tuple(np.array(w, dtype=np.int64) for w in (self.w01, self.w10, self.w11, self.wl))  # type: ignore[return-value]


def round_half_away(x: Fraction) -> int:
    """The integer nearest to ``x``, halves away from zero."""
    sign = -1 if x < 0 else 1
    a = abs(x)
    whole = a.numerator // a.denominator
    return sign * (whole + (1 if a - whole >= Fraction(1, 2) else 0))


@lru_cache(maxsize=64)
def weights(table_rate_hz: int, decimation: int) -> Weights:
    """Weights at table rate R and D ticks per sample (module docstring of ``tables``).

    Raises
    ------
    InputError
        When no slope precision keeps the weights within 16 bits.
    """
    if table_rate_hz < 1 or decimation < 1:
        raise InputError(f"firmware: table rate {table_rate_hz} Hz and decimation {decimation} must be positive")
    s = [Fraction(j, decimation) for j in range(decimation)]
    w01 = tuple(round_half_away(2**F1 * (3 * x**2 - 2 * x**3)) for x in s)
    wl = tuple(round_half_away(2**FL * x) for x in s)
    for f2 in range(F2_MAX, F1, -1):
        scale = Fraction(2**f2, table_rate_hz)
        w10 = tuple(round_half_away(scale * (x**3 - 2 * x**2 + x)) for x in s)
        w11 = tuple(round_half_away(scale * (x**3 - x**2)) for x in s)
        if max(abs(a) + abs(b) for a, b in zip(w10, w11)) < 2**15:
            return Weights(f2, w01, w10, w11, wl)
    raise InputError(f"firmware: no 16-bit slope weights at a table rate of {table_rate_hz} Hz")


def rdiv(n: np.ndarray, d: int) -> np.ndarray:
    """n / d rounded half away from zero (d > 0), with non-negative operands only."""
    n = np.asarray(n, dtype=np.int64)
    half = d // 2
    return np.where(n >= 0, (n + half) // d, -((-n + half) // d))


def rsh(n: np.ndarray, k: int) -> np.ndarray:
    """n / 2^k rounded half away from zero: the firmware's shift of a signed value."""
    return np.asarray(n, dtype=np.int64) if k == 0 else rdiv(n, 2**k)


def hermite(p0: np.ndarray, p1: np.ndarray, m0: np.ndarray, m1: np.ndarray,
            j: np.ndarray, w: Weights, g: int) -> np.ndarray:
    """Integer cubic Hermite at phases ``j`` with the tabulated weights; int64 results."""
    p0, p1, m0, m1, j = (np.asarray(x, dtype=np.int64) for x in (p0, p1, m0, m1, j))
    w01, w10, w11, _ = w.arrays
    slopes = rsh(m0 * w10[j] + m1 * w11[j], w.f2 - F1 - g)
    return p0 + rsh((p1 - p0) * w01[j] + slopes, F1)


def linear(a0: np.ndarray, a1: np.ndarray, j: np.ndarray, w: Weights) -> np.ndarray:
    """Integer linear interpolation ``a0 + rsh((a1 - a0) WL[j], FL)``."""
    a0 = np.asarray(a0, dtype=np.int64)
    wl = w.arrays[3]
    return a0 + rsh((np.asarray(a1, dtype=np.int64) - a0) * wl[np.asarray(j, dtype=np.int64)], FL)


def check_no_overflow(table_rate_hz: int, control_rate_hz: int, shifts: tuple[int, int, int]) -> int:
    """Largest intermediate of the interpolation for any int16 tables; error if >= 2^31."""
    if table_rate_hz < 1 or control_rate_hz % table_rate_hz:
        raise InputError(
            f"firmware: control rate {control_rate_hz} Hz must be a multiple of the table rate {table_rate_hz} Hz"
        )
    if control_rate_hz // table_rate_hz > MAX_DECIMATION:
        raise InputError(f"firmware: a table sample may last at most {MAX_DECIMATION} control ticks, "
                         f"{table_rate_hz} Hz tables at {control_rate_hz} Hz give {control_rate_hz // table_rate_hz}")
    w = weights(table_rate_hz, control_rate_hz // table_rate_hz)
    worst = 65535 * 2**FL + 2**(FL - 1)  # the linear level
    for g in (shifts[0] - shifts[1], shifts[1] - shifts[2]):
        if g < 0 or w.f2 - F1 - g < 1:
            raise InputError(f"firmware: level shifts {shifts} cannot be interpolated (differences 0..{w.f2 - F1 - 1})")
        slope = 32768 * max(abs(a) + abs(b) for a, b in zip(w.w10, w.w11))
        inner = slope + 2 ** (w.f2 - F1 - g - 1)
        outer = 65535 * max(w.w01) + (inner >> (w.f2 - F1 - g)) + 1 + 2 ** (F1 - 1)
        worst = max(worst, inner, outer)
    if worst > LONG_MAX:
        raise InputError(f"firmware: interpolation at {table_rate_hz} Hz would overflow 32 bits ({worst})")
    return worst


def weight_error(w: Weights, g: int, max_step: float, max_slope: float) -> float:
    """Bound (units of the level) of the inner rounding and the weights' roundings.

    ``max_step`` is the largest |p1 - p0| and ``max_slope`` the largest |m| the tables hold.
    """
    return 2.0 ** -(F1 + 1) * (1 + max_step) + 2.0 ** g * 2 * max_slope * 2.0 ** -(w.f2 + 1)


def linear_error(max_step: float) -> float:
    """Bound (units) of the linear weight's rounding for steps up to ``max_step``."""
    return max_step * 2.0 ** -(FL + 1)
