"""Generation of ``trajectory.h`` and ``trajectory.c`` (C89, integer arithmetic only).

The C evaluation mirrors :mod:`elltio.export.firmware.tables` line for line (same formula, same
rounding, same program rule); ``tests/test_cgen.py`` compiles it with
``gcc -std=c89 -pedantic -Wall -Wextra -Werror`` and checks it bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from elltio.export.firmware.tables import KINDS, Tables

PREFIX = "ELLTIO_TRAJ_"

_C_EVAL = r"""
/* n / d rounded half away from zero (d > 0), using only non-negative operands:
   C89 leaves the division of negative integers implementation-defined. */
static long elltio_rdiv(long n, long d)
{
    long half = d / 2L;
    if (n >= 0L) {
        return (n + half) / d;
    }
    return -((-n + half) / d);
}

/* Cubic Hermite at tick j of D between samples p0, p1 of one level, with the next
   level's samples m0, m1 as slopes; g = 2^(shift of this level - shift of the next).
   Every intermediate stays below 2^31 for any int16 tables at these rates. */
static long elltio_hermite(long p0, long p1, long m0, long m1, long j, long g)
{
    const long R = ELLTIO_TRAJ_TABLE_RATE_HZ;
    const long D = ELLTIO_TRAJ_DECIMATION;
    long a = m0 * g;
    long b = m1 * g;
    long d = p1 - p0;
    long c2 = 3L * R * d - 2L * a - b;
    long c3 = -2L * R * d + a + b;
    long u3 = elltio_rdiv(j * c3, D);
    long u2 = elltio_rdiv(j * (c2 + u3), D);
    return p0 + elltio_rdiv(j * (a + u2), D * R);
}

int elltio_traj_eval(int joint, long tick, long *q, long *qd, long *qdd)
{
    const long D = ELLTIO_TRAJ_DECIMATION;
    const elltio_traj_run *run = 0;
    long t0 = 0L;
    long i0;
    long i1;
    long j = 0L;
    int s;
    int done = 0;
    const short *tq;
    const short *tqd;
    const short *tqdd;

    if (joint < 0 || joint >= ELLTIO_TRAJ_N_JOINTS || tick < 0L) {
        return -1;
    }
    for (s = 0; s < ELLTIO_TRAJ_N_RUNS; ++s) {
        long span = elltio_traj_program[s].length * elltio_traj_program[s].repeats * D;
        if (tick < t0 + span) {
            run = &elltio_traj_program[s];
            break;
        }
        t0 += span;
    }
    if (run == 0) {
        /* past the end: the final sample (the rest pose), held */
        run = &elltio_traj_program[ELLTIO_TRAJ_N_RUNS - 1];
        i0 = run->start + run->length - 1L;
        i1 = i0;
        done = 1;
    } else {
        long local = tick - t0;
        long k = local / D;
        long rep = k / run->length;
        long idx = k % run->length;
        j = local % D;
        i0 = run->start + idx;
        if (idx + 1L < run->length) {
            i1 = i0 + 1L;
        } else if (rep + 1L < run->repeats) {
            i1 = run->start;
        } else if (s + 1 < ELLTIO_TRAJ_N_RUNS) {
            i1 = elltio_traj_program[s + 1].start;
        } else {
            i1 = i0;
        }
    }
    tq = elltio_traj_table[joint][0];
    tqd = elltio_traj_table[joint][1];
    tqdd = elltio_traj_table[joint][2];
    *q = elltio_hermite((long)tq[i0], (long)tq[i1], (long)tqd[i0], (long)tqd[i1], j,
                        ELLTIO_TRAJ_G_Q);
    *qd = elltio_hermite((long)tqd[i0], (long)tqd[i1], (long)tqdd[i0], (long)tqdd[i1], j,
                         ELLTIO_TRAJ_G_QD);
    *qdd = (long)tqdd[i0] + elltio_rdiv(j * ((long)tqdd[i1] - (long)tqdd[i0]), D);
    return done;
}
"""


def _int16(v: int) -> str:
    # -32768 is not an int literal on a 16-bit int target: write it as an expression.
    return "(-32767-1)" if v == -32768 else str(int(v))


def _rows(values: np.ndarray, indent: str, per_line: int = 12) -> str:
    items = [_int16(v) for v in values.tolist()]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
    return (",\n" + indent).join(lines)


def header_text(tables: Tables, info: dict[str, Any]) -> str:
    """``trajectory.h``: constants, scales, the types and the evaluation's prototype."""
    sc = tables.scales
    bound = info.get("quantisation_bound", {})
    lines = [
        "/* trajectory.h: exercise tables exported by elltio " + str(info.get("software_version", "")) + ".",
        " * Generated file, do not edit. Values are int16 (short) in binary fixed point:",
        f" *   q_d   [rad]     = value / 2^{sc.q_shift}",
        f" *   qd_d  [rad/s]   = value / 2^{sc.qd_shift}",
        f" *   qdd_d [rad/s^2] = value / 2^{sc.qdd_shift}",
        f" * Tables at {tables.table_rate_hz} Hz, interpolated to the {tables.control_rate_hz} Hz control rate",
        " * by integer cubic Hermite (q from q, qd; qd from qd, qdd; qdd linear).",
    ]
    for joint, b in bound.items():
        lines.append(
            f" * Bound against the continuous routine, {joint}: q {b['q_deg']:.5f} deg, "
            f"qd {b['qd_deg_s']:.5f} deg/s, qdd {b['qdd_deg_s2']:.5f} deg/s^2."
        )
    lines += [" */", "#ifndef ELLTIO_TRAJECTORY_H", "#define ELLTIO_TRAJECTORY_H", ""]
    consts = {
        "N_JOINTS": len(tables.joints),
        "N_SAMPLES": f"{tables.n_samples}L",
        "N_RUNS": len(tables.segments),
        "TABLE_RATE_HZ": f"{tables.table_rate_hz}L",
        "CONTROL_RATE_HZ": f"{tables.control_rate_hz}L",
        "DECIMATION": f"{tables.decimation}L",
        "Q_SHIFT": sc.q_shift, "QD_SHIFT": sc.qd_shift, "QDD_SHIFT": sc.qdd_shift,
        "G_Q": f"{2 ** (sc.q_shift - sc.qd_shift)}L", "G_QD": f"{2 ** (sc.qd_shift - sc.qdd_shift)}L",
        "TOTAL_TICKS": f"{tables.total_ticks}L",
        "SETS": tables.structure.get("sets", 1),
        "REPETITIONS_PER_SET": tables.structure.get("repetitions_per_set", 1),
        "REST_TICKS": f"{tables.structure.get('rest_ticks', 0)}L",
    }
    for k, joint in enumerate(tables.joints):
        consts[f"JOINT_{joint.upper()}"] = k
    for k, kind in enumerate(KINDS):
        consts[f"RUN_{kind.upper()}"] = k
    lines += [f"#define {PREFIX}{name} {value}" for name, value in consts.items()]
    lines += [
        "",
        "/* One run of the program: `length` samples from `start`, played `repeats` times. */",
        "typedef struct {",
        "    long kind;",
        "    long start;",
        "    long length;",
        "    long repeats;",
        "} elltio_traj_run;",
        "",
        "extern const short elltio_traj_table[ELLTIO_TRAJ_N_JOINTS][3][ELLTIO_TRAJ_N_SAMPLES];",
        "extern const elltio_traj_run elltio_traj_program[ELLTIO_TRAJ_N_RUNS];",
        "",
        "/* q_d, qd_d, qdd_d (table units above) of `joint` at control tick `tick` (0 = start).",
        "   Returns 0 during the routine, 1 at or after its end (the rest pose, held),",
        "   -1 for a bad joint or a negative tick. */",
        "int elltio_traj_eval(int joint, long tick, long *q, long *qd, long *qdd);",
        "",
        "#endif /* ELLTIO_TRAJECTORY_H */",
        "",
    ]
    return "\n".join(lines)


def source_text(tables: Tables, info: dict[str, Any]) -> str:
    """``trajectory.c``: the tables, the program and :c:func:`elltio_traj_eval`."""
    parts = [
        "/* trajectory.c: generated by elltio " + str(info.get("software_version", "")) + ", do not edit. */",
        '#include "trajectory.h"',
        "",
        "const short elltio_traj_table[ELLTIO_TRAJ_N_JOINTS][3][ELLTIO_TRAJ_N_SAMPLES] = {",
    ]
    joint_blocks = []
    for k, joint in enumerate(tables.joints):
        levels = []
        for level, name in enumerate(("q", "qd", "qdd")):
            levels.append(f"        /* {joint} {name} */\n        {{\n            "
                          + _rows(tables.data[k, level], "            ") + "\n        }")
        joint_blocks.append("    {\n" + ",\n".join(levels) + "\n    }")
    parts.append(",\n".join(joint_blocks))
    parts += ["};", "", "const elltio_traj_run elltio_traj_program[ELLTIO_TRAJ_N_RUNS] = {"]
    runs = [f"    {{{int(r[0])}L, {int(r[1])}L, {int(r[2])}L, {int(r[3])}L}}  /* {KINDS[int(r[0])]} */"
            for r in tables.segments]
    parts.append(_join_runs(runs))
    parts += ["};", _C_EVAL]
    return "\n".join(parts)


def _join_runs(runs: list[str]) -> str:
    out = []
    for i, r in enumerate(runs):
        body, comment = r.split("  /*", 1)
        sep = "," if i < len(runs) - 1 else ""
        out.append(f"{body}{sep}  /*{comment}")
    return "\n".join(out)
