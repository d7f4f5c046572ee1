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
#: Fraction bits of the weights: 16, so that the final shift is a move of two bytes.
F1 = FL = 16
#: Largest |p1 - p0| between two samples played one after the other, in units of the level.
MAX_STEP = 2**14 - 1
#: Most control ticks per table sample (W01 must stay below 2^16; 8 bytes of flash a tick).
MAX_DECIMATION = 256


@dataclass(frozen=True)
class Weights:
    """The Hermite and linear weights at each phase j = 0..D-1 of one (table rate, D)."""

    g_min: int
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
def weights(table_rate_hz: int, decimation: int, g_min: int = 1) -> Weights:
    """Weights at table rate R, D ticks per sample, slopes at 2^(F1 + g_min) (``tables`` docstring).

    Raises
    ------
    InputError
        When the decimation or the slope weights do not fit 16 bits.
    """
    if table_rate_hz < 1 or not 1 <= decimation <= MAX_DECIMATION or g_min < 0:
        raise InputError(f"firmware: a table sample may last 1 to {MAX_DECIMATION} control ticks, "
                         f"{table_rate_hz} Hz tables give {decimation}")
    s = [Fraction(j, decimation) for j in range(decimation)]
    w01 = tuple(round_half_away(2**F1 * (3 * x**2 - 2 * x**3)) for x in s)
    wl = tuple(round_half_away(2**FL * x) for x in s)
    scale = Fraction(2 ** (F1 + g_min), table_rate_hz)
    w10 = tuple(round_half_away(scale * (x**3 - 2 * x**2 + x)) for x in s)
    w11 = tuple(round_half_away(scale * (x**3 - x**2)) for x in s)
    if max(abs(a) + abs(b) for a, b in zip(w10, w11)) >= 2**15 or max(w01) >= 2**16:
        raise InputError(f"firmware: no 16-bit weights at a table rate of {table_rate_hz} Hz")
    return Weights(g_min, w01, w10, w11, wl)


def rsh(n: np.ndarray, k: int) -> np.ndarray:
    """floor(n / 2^k + 1/2): n / 2^k rounded, halves up (the firmware's biased unsigned shift)."""
    return (np.asarray(n, dtype=np.int64) + (1 << (k - 1))) >> k


def _check_steps(p0: np.ndarray, p1: np.ndarray) -> None:
    if np.any(np.abs(p1 - p0) > MAX_STEP):
        raise InputError(f"firmware: two samples played in a row differ by more than {MAX_STEP} units")


def hermite(p0: np.ndarray, p1: np.ndarray, m0: np.ndarray, m1: np.ndarray,
            j: np.ndarray, w: Weights, g: int) -> np.ndarray:
    """Integer cubic Hermite at phases ``j`` with the tabulated weights; int64 results."""
    p0, p1, m0, m1, j = (np.asarray(x, dtype=np.int64) for x in (p0, p1, m0, m1, j))
    _check_steps(p0, p1)
    w01, w10, w11, _ = w.arrays
    slopes = (m0 * w10[j] + m1 * w11[j]) * 2 ** (g - w.g_min)
    return p0 + rsh((p1 - p0) * w01[j] + slopes, F1)


def linear(a0: np.ndarray, a1: np.ndarray, j: np.ndarray, w: Weights) -> np.ndarray:
    """Integer linear interpolation ``a0 + rsh((a1 - a0) WL[j], FL)``."""
    a0, a1 = np.asarray(a0, dtype=np.int64), np.asarray(a1, dtype=np.int64)
    _check_steps(a0, a1)
    wl = w.arrays[3]
    return a0 + rsh((a1 - a0) * wl[np.asarray(j, dtype=np.int64)], FL)


def check_no_overflow(table_rate_hz: int, control_rate_hz: int, shifts: tuple[int, int, int]) -> int:
    """Largest |intermediate| + rounding of the interpolation for steps up to :data:`MAX_STEP`.

    The firmware's rounding adds 2^15 + 2^31 to an intermediate in unsigned 32-bit
    arithmetic, which is exact while |intermediate| + 2^15 < 2^31: an error otherwise.
    """
    if table_rate_hz < 1 or control_rate_hz % table_rate_hz:
        raise InputError(
            f"firmware: control rate {control_rate_hz} Hz must be a multiple of the table rate {table_rate_hz} Hz"
        )
    gs = (shifts[0] - shifts[1], shifts[1] - shifts[2])
    if min(gs) < 0 or max(gs) > 4:
        raise InputError(f"firmware: level shifts {shifts} cannot be interpolated (differences 0..4)")
    w = weights(table_rate_hz, control_rate_hz // table_rate_hz, min(gs))
    worst = MAX_STEP * max(w.wl) + 2 ** (FL - 1)  # the linear level
    for g in gs:
        slope = 32768 * max(abs(a) + abs(b) for a, b in zip(w.w10, w.w11)) * 2 ** (g - w.g_min)
        worst = max(worst, MAX_STEP * max(w.w01) + slope + 2 ** (F1 - 1))
    if worst >= LONG_MAX:
        raise InputError(f"firmware: interpolation at {table_rate_hz} Hz would overflow 32 bits ({worst})")
    return worst


def weight_error(w: Weights, g: int, max_step: float, max_slope: float) -> float:
    """Bound (units of the level) of the weights' roundings.

    W01 is rounded to half a unit of 2^-F1 and W10, W11 to half a unit of
    2^-(F1 + g_min) (their products are scaled by 2^(g - g_min)); ``max_step`` is the
    largest |p1 - p0| and ``max_slope`` the largest |m| the tables hold.
    """
    return 2.0 ** -(F1 + 1) * max_step + 2.0 ** g * 2 * max_slope * 2.0 ** -(F1 + w.g_min + 1)


def linear_error(max_step: float) -> float:
    """Bound (units) of the linear weight's rounding for steps up to ``max_step``."""
    return max_step * 2.0 ** -(FL + 1)
