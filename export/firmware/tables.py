"""Fixed-point firmware tables and their evaluation, exactly as the firmware does it.

Scales (:data:`SCALES`, stored in every table file): int16 values with

- q_d:   2^-14 rad per unit   (6.1e-5 rad = 0.0035 deg; range +-2 rad = +-114.6 deg),
- qd_d:  2^-13 rad/s per unit (1.2e-4 rad/s;           range +-4 rad/s = +-229 deg/s),
- qdd_d: 2^-12 rad/s^2 per unit (2.4e-4 rad/s^2;       range +-8 rad/s^2 = +-458 deg/s^2).

They hold the comfort ranges (knee 0..60 deg, ankle -14..2 deg) and the default motion
limits with a wide margin. A value that does not fit is a :class:`SafetyError` naming
the joint, the time and the value (no silent overflow).

Interpolation (the one definition; ``trajectory.c`` is generated from the same text).
With R the table rate, D = control rate / R ticks per sample, j = 0..D-1 the tick
within a sample interval, (p0, p1) two consecutive samples of one level and (m0, m1)
the samples of the next level (its derivative), G = 2^(shift_level - shift_next):

    a = m0 G, b = m1 G, d = p1 - p0
    c2 = 3 R d - 2 a - b,  c3 = -2 R d + a + b
    u3 = rdiv(j c3, D);  u2 = rdiv(j (c2 + u3), D)
    value = p0 + rdiv(j (a + u2), D R)

which is the cubic Hermite p0 h00 + h m0 h10 + p1 h01 + h m1 h11 at s = j/D in the
units of p (Horner form, three roundings). ``rdiv(n, d)`` rounds n/d half away from
zero using only non-negative operands (C89 leaves the division of negatives
implementation-defined). q_d uses (q, qd), qd_d uses (qd, qdd); qdd_d is linear:
``a0 + rdiv(j (a1 - a0), D)``. For every int16 input the intermediates stay below
2^31 (checked by :func:`check_no_overflow` for the rates in use), so 32-bit ``long``
suffices.

Program: runs of samples ``(start, length, repeats)``. At control tick k, the run is
found by its tick span ``length*repeats*D``; the sample after a run's last sample is
the run's first (while repetitions remain), else the next run's first, else itself.
Ticks at or past the end give the final sample.

Error bound against the continuous routine (per joint, :func:`quantisation_bound`):
|q_fw - q| <= (2 + 1/R) dq + h dqd / 4 + h^4 max|q''''| / 384; one level up,
|qd_fw - qd| <= (1.5 + 1/R) dqd + h dqdd / 4 + h^4 max|q'''''| / 384; and
|qdd_fw - qdd| <= 1.5 dqdd + h^2 max|q''''| / 8. The terms: half a unit for the sample's
rounding (a whole one for q next to a comfort limit, which is rounded inwards), half
for the output's rounding plus 1/R for the two inner roundings, half for the ramp left
after the warm-up, the slopes' rounding through the Hermite basis (|h10|+|h11| <= 1/4),
and the interpolation error of a cubic Hermite (linear for qdd). The derivative peaks
are taken on a 1 ms grid with a margin of 1.5 (:data:`PEAK_MARGIN`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.export.errors import InputError, SafetyError
from elltio.export.routine.build import Routine

KINDS = ("approach", "warmup", "period_tail", "period", "rest_in", "hold", "rest_out", "stop", "final")
LEVELS = ("q", "qd", "qdd")
LONG_MAX = 2**31 - 1
#: Margin on derivative peaks estimated on a 1 ms grid (for the stated bound).
PEAK_MARGIN = 1.5


@dataclass(frozen=True)
class Scales:
    """Binary scales: a level's value in SI units is ``int * 2**-shift``."""

    q_shift: int = 14
    qd_shift: int = 13
    qdd_shift: int = 12

    @property
    def shifts(self) -> tuple[int, int, int]:
        """(q, qd, qdd) shifts."""
        return self.q_shift, self.qd_shift, self.qdd_shift

    @property
    def lsb(self) -> tuple[float, float, float]:
        """One unit of each level in rad, rad/s, rad/s^2."""
        return tuple(2.0 ** -s for s in self.shifts)  # type: ignore[return-value]


SCALES = Scales()


@dataclass
class Tables:
    """Integer tables and program of one routine (what the firmware holds).

    Attributes
    ----------
    joints
        Joint names in table order.
    table_rate_hz, control_rate_hz
        Rates (integers, control a multiple of table).
    scales
        The binary scales.
    data
        Array (n_joints, 3, n_samples) int16: q, qd, qdd.
    segments
        Array (n_segments, 4) int64: kind code (index in :data:`KINDS`), start, length, repeats.
    structure
        ``{"sets", "repetitions_per_set", "rest_ticks"}``.
    """

    joints: tuple[str, ...]
    table_rate_hz: int
    control_rate_hz: int
    scales: Scales
    data: np.ndarray
    segments: np.ndarray
    structure: dict[str, int] = field(default_factory=dict)

    @property
    def decimation(self) -> int:
        """Control ticks per table sample."""
        return self.control_rate_hz // self.table_rate_hz

    @property
    def n_samples(self) -> int:
        """Samples per joint and level."""
        return int(self.data.shape[2])

    @property
    def run_ticks(self) -> np.ndarray:
        """Ticks each run lasts."""
        return self.segments[:, 2] * self.segments[:, 3] * self.decimation

    @property
    def total_ticks(self) -> int:
        """Ticks of the whole routine (the final sample is reached at this tick)."""
        return int(self.run_ticks.sum())

    def memory_bytes(self) -> dict[str, int]:
        """Bytes in the firmware: int16 tables and the program (four 32-bit longs a run)."""
        tables = int(self.data.size) * 2
        program = int(self.segments.shape[0]) * 4 * 4
        return {"tables": tables, "program": program, "total": tables + program}


def rdiv(n: np.ndarray, d: int) -> np.ndarray:
    """n / d rounded half away from zero (d > 0), with non-negative operands only."""
    n = np.asarray(n, dtype=np.int64)
    half = d // 2
    return np.where(n >= 0, (n + half) // d, -((-n + half) // d))


def hermite(p0: np.ndarray, p1: np.ndarray, m0: np.ndarray, m1: np.ndarray,
            j: np.ndarray, D: int, R: int, G: int) -> np.ndarray:
    """Integer cubic Hermite (module docstring), vectorised; int64 results."""
    p0, p1, m0, m1, j = (np.asarray(x, dtype=np.int64) for x in (p0, p1, m0, m1, j))
    a, b, d = m0 * G, m1 * G, p1 - p0
    c2 = 3 * R * d - 2 * a - b
    c3 = -2 * R * d + a + b
    u3 = rdiv(j * c3, D)
    u2 = rdiv(j * (c2 + u3), D)
    return p0 + rdiv(j * (a + u2), D * R)


def linear(a0: np.ndarray, a1: np.ndarray, j: np.ndarray, D: int) -> np.ndarray:
    """Integer linear interpolation ``a0 + rdiv(j (a1 - a0), D)``."""
    a0 = np.asarray(a0, dtype=np.int64)
    return a0 + rdiv(np.asarray(j, dtype=np.int64) * (np.asarray(a1, dtype=np.int64) - a0), D)


def check_no_overflow(table_rate_hz: int, control_rate_hz: int, scales: Scales = SCALES) -> int:
    """Largest intermediate of the interpolation for any int16 tables; error if >= 2^31."""
    if table_rate_hz < 1 or control_rate_hz % table_rate_hz:
        raise InputError(
            f"firmware: control rate {control_rate_hz} Hz must be a multiple of the table rate {table_rate_hz} Hz"
        )
    R, D = table_rate_hz, control_rate_hz // table_rate_hz
    worst = 0
    for g_shift in (scales.q_shift - scales.qd_shift, scales.qd_shift - scales.qdd_shift):
        if g_shift < 0:
            raise InputError("firmware: each level's shift must not be below the next level's")
        a = 32768 * 2**g_shift
        c2, c3 = 3 * R * 65535 + 3 * a, 2 * R * 65535 + 2 * a
        worst = max(worst, D * (a + c2 + c3), D * R)
    if worst > LONG_MAX:
        raise InputError(f"firmware: interpolation at {R} Hz x {D} would overflow 32 bits ({worst})")
    return worst


def tick_indices(tables: Tables, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample, next sample, phase j) at each control tick (the program rule)."""
    ticks = np.asarray(ticks, dtype=np.int64)
    seg = tables.segments
    D = tables.decimation
    ends = np.cumsum(tables.run_ticks)
    starts_t = ends - tables.run_ticks
    past = ticks >= tables.total_ticks
    s = np.minimum(np.searchsorted(ends, ticks, side="right"), len(seg) - 1)
    local = np.where(past, 0, ticks - starts_t[s])
    run_i, j = local // D, local % D
    length, repeats, start = seg[s, 2], seg[s, 3], seg[s, 1]
    rep, idx = run_i // length, run_i % length
    sample = start + idx
    nxt_seg_start = seg[np.minimum(s + 1, len(seg) - 1), 1]
    nxt = np.where(idx + 1 < length, sample + 1,
                   np.where(rep + 1 < repeats, start, np.where(s + 1 < len(seg), nxt_seg_start, sample)))
    final = seg[-1, 1] + seg[-1, 2] - 1
    sample = np.where(past, final, sample)
    nxt = np.where(past, final, nxt)
    j = np.where(past, 0, j)
    return sample, nxt, j


def evaluate_ticks(tables: Tables, joint: int, ticks: np.ndarray,
                   indices: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer q_d, qd_d, qdd_d of one joint at control ticks, as the firmware computes them.

    ``indices`` may pass :func:`tick_indices` of the same ticks, computed once for all joints.
    """
    i0, i1, j = tick_indices(tables, ticks) if indices is None else indices
    q, qd, qdd = (tables.data[joint, k].astype(np.int64) for k in range(3))
    R, D = tables.table_rate_hz, tables.decimation
    sc = tables.scales
    g1, g2 = 2 ** (sc.q_shift - sc.qd_shift), 2 ** (sc.qd_shift - sc.qdd_shift)
    return (hermite(q[i0], q[i1], qd[i0], qd[i1], j, D, R, g1),
            hermite(qd[i0], qd[i1], qdd[i0], qdd[i1], j, D, R, g2),
            linear(qdd[i0], qdd[i1], j, D))


def reference(tables: Tables) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The firmware reference at every tick 0..total_ticks, in SI units, arrays (N, n_joints)."""
    ticks = np.arange(tables.total_ticks + 1, dtype=np.int64)
    t = ticks / float(tables.control_rate_hz)
    out = [np.empty((ticks.size, len(tables.joints))) for _ in range(3)]
    indices = tick_indices(tables, ticks)
    for k in range(len(tables.joints)):
        for level, (vals, lsb) in enumerate(zip(evaluate_ticks(tables, k, ticks, indices), tables.scales.lsb)):
            out[level][:, k] = vals * lsb
    return t, out[0], out[1], out[2]


def sample_times(routine: Routine) -> np.ndarray:
    """Time (s) at which each table sample is first played."""
    first = np.full(routine.n_samples, np.nan)
    t0 = 0.0
    h = 1.0 / routine.rate_hz
    for seg in routine.segments:
        idx = np.arange(seg.start, seg.start + seg.length)
        unset = np.isnan(first[idx])
        first[idx[unset]] = t0 + (idx[unset] - seg.start) * h
        t0 += seg.length * seg.repeats * h
    return first


#: The firmware counts control ticks in a C ``long`` (at least 32 bits, signed).
MAX_TICKS = 2**31 - 1


def quantise(routine: Routine, control_rate_hz: int, scales: Scales = SCALES,
             ranges: dict[str, tuple[float, float]] | None = None) -> Tables:
    """Round the routine's samples to int16 at ``scales``.

    Rounding is to the nearest unit, except that a position inside its joint's
    ``ranges`` (the comfort range, rad) is never rounded out of it: a hold at the
    comfort limit (the paper's ankle at 2 deg) stays at or inside the limit.

    Raises
    ------
    SafetyError
        Naming joint, level, time and value of the first sample out of range, per joint and level.
    """
    check_no_overflow(routine.rate_hz, control_rate_hz, scales)
    times = sample_times(routine)
    data = np.empty((len(routine.joints), 3, routine.n_samples), dtype=np.int16)
    problems = []
    units = ("rad", "rad/s", "rad/s^2")
    for k, joint in enumerate(routine.joints):
        for level in range(3):
            x = routine.samples[joint][:, level] / scales.lsb[level]
            ints = np.floor(x + 0.5)
            if level == 0 and ranges is not None and joint in ranges:
                lo, hi = ranges[joint]
                v = routine.samples[joint][:, 0]
                ints = np.where((v <= hi) & (ints * scales.lsb[0] > hi), np.floor(hi / scales.lsb[0]), ints)
                ints = np.where((v >= lo) & (ints * scales.lsb[0] < lo), np.ceil(lo / scales.lsb[0]), ints)
            bad = np.flatnonzero((ints < -32768) | (ints > 32767) | ~np.isfinite(ints))
            if bad.size:
                i = int(bad[0])
                value = routine.samples[joint][i, level]
                problems.append(
                    f"table range: {joint} {LEVELS[level]}_d = {value:.4g} {units[level]} at t = {times[i]:.3f} s "
                    f"does not fit int16 at 2^-{scales.shifts[level]} {units[level]} per unit "
                    f"(range +-{32768 * scales.lsb[level]:g} {units[level]})"
                )
                continue
            data[k, level] = ints.astype(np.int16)
    if problems:
        raise SafetyError("; ".join(problems))
    segments = np.array(
        [(KINDS.index(s.kind), s.start, s.length, s.repeats) for s in routine.segments], dtype=np.int64
    )
    st = routine.structure
    D = control_rate_hz // routine.rate_hz
    structure = {"sets": int(st["sets"]), "repetitions_per_set": int(st["repetitions_per_set"]),
                 "rest_ticks": int(round(st["rest_s"] * routine.rate_hz)) * D}
    tables = Tables(tuple(routine.joints), routine.rate_hz, control_rate_hz, scales, data, segments, structure)
    if tables.total_ticks > MAX_TICKS:
        raise SafetyError(
            f"routine length: {tables.total_ticks} control ticks ({tables.total_ticks / control_rate_hz:.0f} s) "
            f"exceed the firmware's signed 32-bit tick counter ({MAX_TICKS} ticks) by {tables.total_ticks - MAX_TICKS}"
        )
    return tables


def _peaks(routine: Routine, joint: str) -> tuple[float, float, float]:
    """max |q'''|, |q''''|, |q'''''| over the stored blocks (finite differences of qdd, 1 ms)."""
    dt = 1e-3
    h = 1.0 / routine.rate_hz
    peaks = np.zeros(3)
    seen = set()
    for seg in routine.segments:
        key = (seg.piece, seg.start)
        if key in seen or seg.kind in ("hold", "final"):
            continue
        seen.add(key)
        u = seg.u0 + np.arange(0.0, seg.length * h + dt / 2, dt)
        _, _, qdd = routine.pieces[seg.piece][joint](u)
        for k in range(3):
            diff = np.diff(qdd, n=k + 1) / dt ** (k + 1)
            if diff.size:
                peaks[k] = max(peaks[k], float(np.max(np.abs(diff))))
    return tuple(PEAK_MARGIN * peaks)  # type: ignore[return-value]


def quantisation_bound(routine: Routine, tables: Tables) -> dict[str, dict[str, float]]:
    """Stated bound of |firmware - continuous| per joint (rad, rad/s, rad/s^2, and degrees)."""
    R = tables.table_rate_hz
    h = 1.0 / R
    dq, dqd, dqdd = tables.scales.lsb
    out = {}
    for joint in routine.joints:
        _, m4, m5 = _peaks(routine, joint)
        b = {
            "q_rad": (2.0 + 1.0 / R) * dq + h * dqd / 4 + h**4 * m4 / 384,
            "qd_rad_s": (1.5 + 1.0 / R) * dqd + h * dqdd / 4 + h**4 * m5 / 384,
            "qdd_rad_s2": 1.5 * dqdd + h * h * m4 / 8,
        }
        b.update({k.replace("rad", "deg"): math.degrees(v) for k, v in list(b.items())})
        out[joint] = b
    return out


def build_tables(routine: Routine, control_rate_hz: int) -> tuple[Tables, dict[str, Any]]:
    """Quantise a routine and state its error bound: ``(tables, bound)``."""
    tables = quantise(routine, control_rate_hz)
    return tables, quantisation_bound(routine, tables)
