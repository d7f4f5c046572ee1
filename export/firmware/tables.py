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
within a sample interval and s = j/D, the cubic Hermite basis is tabulated once per
phase j (:func:`weights`: exact rationals rounded half away from zero; F1 = 16, and
g_min the smaller of the two level-shift differences):

    W01[j] = round(2^F1 (3 s^2 - 2 s^3))                 (unsigned 16 bits)
    W10[j] = round(2^(F1 + g_min) (s^3 - 2 s^2 + s) / R)  (signed 16 bits)
    W11[j] = round(2^(F1 + g_min) (s^3 - s^2) / R)
    WL[j]  = round(2^F1 s)                                (unsigned 16 bits)

For two consecutive samples (p0, p1) of one level and (m0, m1) of the next level
(its derivative), g = shift_level - shift_next:

    value = p0 + rsh((p1 - p0) W01[j] + (m0 W10[j] + m1 W11[j]) 2^(g - g_min), F1)

which is the cubic Hermite p0 h00 + h m0 h10 + p1 h01 + h m1 h11 at s, in the units of
p, with a single rounding. ``rsh(n, 16)`` is floor(n / 2^16 + 1/2): the firmware adds
2^31 + 2^15 in unsigned 32-bit arithmetic and takes the upper half (well defined in
C89 for any sign, a move of two bytes on an 8-bit CPU). There is no division: products
of two 16-bit factors and that shift, for any D up to 256. q_d uses (q, qd), qd_d uses
(qd, qdd); qdd_d is linear: ``a0 + rsh((a1 - a0) WL[j], F1)``. Two samples played one
after the other may differ by at most 2^14 - 1 units at every level (1 rad of q within
one sample: far beyond any motion limit; :func:`check_steps`), so for every such
table the intermediates stay below 2^31 - 2^15 (:func:`check_no_overflow`).

Program: runs of samples ``(start, length, repeats)``. At control tick k, the run is
found by its tick span ``length*repeats*D``; the sample after a run's last sample is
the run's first (while repetitions remain), else the next run's first, else itself.
Ticks at or past the end give the final sample.

Error bound against the continuous routine (per joint, :func:`quantisation_bound`):
|q_fw - q| <= (2 + e) dq + h dqd / 4 + h^4 max|q''''| / 384; one level up,
|qd_fw - qd| <= (1.5 + e) dqd + h dqdd / 4 + h^4 max|q'''''| / 384; and
|qdd_fw - qdd| <= (1.5 + e) dqdd + h^2 max|q''''| / 8. The terms: half a unit for the sample's
rounding (a whole one for q next to a comfort limit, which is rounded inwards), half
for the output's rounding plus e for the tabulated weights (the weights' roundings
times the largest step and slopes the tables hold:
:func:`elltio.export.firmware.interp.weight_error`, a few hundredths of a unit), half for the ramp left
after the warm-up, the slopes' rounding through the Hermite basis (|h10|+|h11| <= 1/4),
and the interpolation error of a cubic Hermite (linear for qdd). The derivative peaks
are taken on a 1 ms grid with a margin of 1.5 (:data:`PEAK_MARGIN`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from elltio.export.errors import SafetyError
from elltio.export.firmware.interp import (  # noqa: F401  (rsh: the arithmetic's public name)
    LONG_MAX, MAX_STEP, Weights, check_no_overflow, hermite, linear, linear_error, rsh, weight_error, weights,
)
from elltio.export.routine.build import Routine

KINDS = ("approach", "warmup", "period_tail", "period", "rest_in", "hold", "rest_out", "stop", "final")
LEVELS = ("q", "qd", "qdd")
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

    @property
    def weights(self) -> Weights:
        """The interpolation weights at this table rate and decimation."""
        sc = self.scales
        return weights(self.table_rate_hz, self.decimation, min(sc.q_shift - sc.qd_shift, sc.qd_shift - sc.qdd_shift))

    def memory_bytes(self) -> dict[str, int]:
        """Flash bytes in the firmware: int16 tables, the program and the weights.

        The program is five 32-bit words a run (the four of ``trajectory.bin`` and its
        first tick); the weights are four int16 per phase.
        """
        tables = int(self.data.size) * 2
        program = int(self.segments.shape[0]) * 5 * 4
        interpolation = 4 * 2 * self.decimation
        return {"tables": tables, "program": program, "interpolation": interpolation,
                "total": tables + program + interpolation}

    def largest_object_bytes(self) -> int:
        """Bytes of the largest single array the C holds (one joint's samples, or the program)."""
        return max(self.n_samples * 6, int(self.segments.shape[0]) * 16)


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
    w = tables.weights
    sc = tables.scales
    g1, g2 = sc.q_shift - sc.qd_shift, sc.qd_shift - sc.qdd_shift
    return (hermite(q[i0], q[i1], qd[i0], qd[i1], j, w, g1),
            hermite(qd[i0], qd[i1], qdd[i0], qdd[i1], j, w, g2),
            linear(qdd[i0], qdd[i1], j, w))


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
    check_no_overflow(routine.rate_hz, control_rate_hz, scales.shifts)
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
    check_steps(tables)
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


def _steps_and_slopes(tables: Tables, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Largest |p1 - p0| over the intervals played and largest |value|, per level (units)."""
    ticks = np.arange(0, tables.total_ticks + 1, tables.decimation, dtype=np.int64)
    i0, i1, _ = tick_indices(tables, ticks)
    data = tables.data[joint].astype(np.int64)
    return np.abs(data[:, i1] - data[:, i0]).max(axis=1), np.abs(data).max(axis=1)


def check_steps(tables: Tables) -> None:
    """Refuse tables with two samples played in a row more than ``MAX_STEP`` units apart.

    Raises
    ------
    SafetyError
        Naming the joint, the level, the time and the step.
    """
    ticks = np.arange(0, tables.total_ticks + 1, tables.decimation, dtype=np.int64)
    i0, i1, _ = tick_indices(tables, ticks)
    for k, joint in enumerate(tables.joints):
        steps = np.abs(tables.data[k][:, i1].astype(np.int64) - tables.data[k][:, i0])
        for level in range(3):
            if steps[level].max() > MAX_STEP:
                at = int(np.argmax(steps[level]))
                raise SafetyError(
                    f"table step: {joint} {LEVELS[level]}_d jumps by {int(steps[level, at])} units between two "
                    f"samples at t = {ticks[at] / tables.control_rate_hz:.3f} s (at most {MAX_STEP})")


def quantisation_bound(routine: Routine, tables: Tables) -> dict[str, dict[str, float]]:
    """Stated bound of |firmware - continuous| per joint (rad, rad/s, rad/s^2, and degrees)."""
    R = tables.table_rate_hz
    h = 1.0 / R
    dq, dqd, dqdd = tables.scales.lsb
    sc = tables.scales
    w = tables.weights
    out = {}
    for k, joint in enumerate(routine.joints):
        _, m4, m5 = _peaks(routine, joint)
        steps, peaks = _steps_and_slopes(tables, k)
        e_q = weight_error(w, sc.q_shift - sc.qd_shift, steps[0], peaks[1])
        e_qd = weight_error(w, sc.qd_shift - sc.qdd_shift, steps[1], peaks[2])
        b = {
            "q_rad": (2.0 + e_q) * dq + h * dqd / 4 + h**4 * m4 / 384,
            "qd_rad_s": (1.5 + e_qd) * dqd + h * dqdd / 4 + h**4 * m5 / 384,
            "qdd_rad_s2": (1.5 + linear_error(steps[2])) * dqdd + h * h * m4 / 8,
        }
        b.update({k.replace("rad", "deg"): math.degrees(v) for k, v in list(b.items())})
        out[joint] = b
    return out


def build_tables(routine: Routine, control_rate_hz: int) -> tuple[Tables, dict[str, Any]]:
    """Quantise a routine and state its error bound: ``(tables, bound)``."""
    tables = quantise(routine, control_rate_hz)
    return tables, quantisation_bound(routine, tables)
