"""Generation of the C files (C89, integer arithmetic only, no division per tick).

``trajectory.h`` / ``trajectory.c``: the tables, the program and ``PREFIX_eval``;
``trajectory_bin.h`` / ``trajectory_bin.c``: a reader of ``trajectory.bin`` with its CRC
check. Every external symbol, macro and header guard starts with the C prefix
(``elltio_traj`` by default), so exports with different prefixes link into one
firmware. The evaluation mirrors :mod:`elltio.export.firmware.tables` line for line;
``tests/test_cgen.py`` and ``tests/test_cross.py`` compile it for the host, an AVR and
a Cortex-M0 and check it bit for bit. :func:`c_files` regenerates the text from the
tables and the options recorded in ``trajectory.json`` (``c_options``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from elltio.export.firmware import creader, csrc
from elltio.export.firmware.tables import KINDS, Tables, evaluate_ticks, tick_indices
from elltio.export.firmware.targets import Target, check_prefix, get_target

DEFAULT_PREFIX = "elltio_traj"
C_FILES = ("trajectory.h", "trajectory.c", "trajectory_bin.h", "trajectory_bin.c")


def _fill(text: str, prefix: str) -> str:
    return text.replace("@p@", prefix).replace("@P@", prefix.upper())


def _int16(v: int) -> str:
    # -32768 is not an int literal on a 16-bit int target: write it as an expression;
    # above 32767 (unsigned weights) the literal needs its U.
    return "(-32767-1)" if v == -32768 else f"{int(v)}U" if v > 32767 else str(int(v))


def _rows(values: Any, indent: str, per_line: int = 12) -> str:
    items = [_int16(v) for v in np.asarray(values).tolist()]
    lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)] or ["0"]
    return (",\n" + indent).join(lines)


def _constants(tables: Tables) -> dict[str, Any]:
    sc = tables.scales
    w = tables.weights
    final = int(tables.segments[-1, 1] + tables.segments[-1, 2] - 1)
    consts: dict[str, Any] = {
        "N_JOINTS": len(tables.joints), "N_SAMPLES": f"{tables.n_samples}L", "N_RUNS": len(tables.segments),
        "TABLE_RATE_HZ": f"{tables.table_rate_hz}L", "CONTROL_RATE_HZ": f"{tables.control_rate_hz}L",
        "DECIMATION": tables.decimation,
        "Q_SHIFT": sc.q_shift, "QD_SHIFT": sc.qd_shift, "QDD_SHIFT": sc.qdd_shift,
        "SLOPE_MUL_Q": f"{2 ** (sc.q_shift - sc.qd_shift - w.g_min)}L",
        "SLOPE_MUL_QD": f"{2 ** (sc.qd_shift - sc.qdd_shift - w.g_min)}L",
        "TOTAL_TICKS": f"{tables.total_ticks}L", "FINAL_SAMPLE": f"{final}UL",
        "SETS": tables.structure.get("sets", 1),
        "REPETITIONS_PER_SET": tables.structure.get("repetitions_per_set", 1),
        "REST_TICKS": f"{tables.structure.get('rest_ticks', 0)}L",
    }
    for k, joint in enumerate(tables.joints):
        consts[f"JOINT_{joint.upper()}"] = k
        consts[f"REST_Q_{joint.upper()}"] = f"{_int16(int(tables.data[k, 0, final]))}L"
    for k, kind in enumerate(KINDS):
        consts[f"RUN_{kind.upper()}"] = k
    return consts


def _types(prefix: str) -> str:
    return _fill(csrc.TYPES, prefix)


def header_text(tables: Tables, info: dict[str, Any], prefix: str = DEFAULT_PREFIX,
                target: Target | None = None) -> str:
    """``trajectory.h``: constants, scales, the design, the types and the prototypes."""
    target = get_target(None) if target is None else target
    P = prefix.upper()
    sc = tables.scales
    lines = [
        "/* trajectory.h: exercise tables exported by elltio " + str(info.get("software_version", "")) + ".",
        f" * Generated file, do not edit. Target {target.name}: {target.description}.",
        " * Values are int16 (short) in binary fixed point:",
        f" *   q_d   [rad]     = value / 2^{sc.q_shift}",
        f" *   qd_d  [rad/s]   = value / 2^{sc.qd_shift}",
        f" *   qdd_d [rad/s^2] = value / 2^{sc.qdd_shift}",
        f" * Tables at {tables.table_rate_hz} Hz, interpolated to the {tables.control_rate_hz} Hz control rate",
        " * by integer cubic Hermite (q from q, qd; qd from qd, qdd; qdd linear).",
    ]
    for joint, b in info.get("quantisation_bound", {}).items():
        lines.append(f" * Bound against the continuous routine, {joint}: q {b['q_deg']:.5f} deg, "
                     f"qd {b['qd_deg_s']:.5f} deg/s, qdd {b['qdd_deg_s2']:.5f} deg/s^2.")
    lines += [_fill(csrc.DESIGN, prefix).strip("\n"), " */", f"#ifndef {P}_H", f"#define {P}_H",
              _types(prefix).strip("\n"), _fill(csrc.PLACEMENT[target.placement], prefix).strip("\n"), "",
              "#ifdef __cplusplus", 'extern "C" {', "#endif", ""]
    lines += [f"#define {P}_{name} {value}" for name, value in _constants(tables).items()]
    lines += ["", f"/* The program and the tables (in flash when {P}_IN_FLASH: read them with"
              " pgm_read_*_far). */", f"extern const {prefix}_run {prefix}_program[{P}_N_RUNS] {P}_FLASH;"]
    lines += [f"extern const short {prefix}_{j}[{P}_N_SAMPLES][3] {P}_FLASH; /* per sample: q, qd, qdd */"
              for j in tables.joints]
    lines += [
        "",
        "/* q_d, qd_d, qdd_d (table units above) of `joint` at control tick `tick` (0 = start);",
        "   return values and the safe hold on an error: see the top of this file. */",
        f"int {prefix}_eval(int joint, long tick, long *q, long *qd, long *qdd);",
        "/* Cursor API: move the shared cursor to `tick` and evaluate every joint there",
        f"   ({prefix}_eval does it on its first call at a tick). */",
        f"void {prefix}_goto(long tick);",
        "", "#ifdef __cplusplus", "}", "#endif", f"#endif /* {P}_H */", "",
    ]
    return "\n".join(lines)


def _cursor0(tables: Tables, prefix: str) -> str:
    """The cursor's static initialiser: at tick 0 with its samples and outputs, so the first tick costs nothing."""
    i0, i1, _ = tick_indices(tables, np.array([0]))
    s = tables.segments[0]
    v = ", ".join("{" + ", ".join(_int16(int(tables.data[k, lv, i])) for i_lv in range(3)
                                  for lv, i in ((i_lv, i0[0]), (i_lv, i1[0]))) + "}" for k in range(len(tables.joints)))
    out = ", ".join("{" + ", ".join(f"{int(x[0])}L" for x in evaluate_ticks(tables, k, np.array([0]))) + "}"
                    for k in range(len(tables.joints)))
    return (f"{{0L, {int(s[1])}UL, {int(s[2])}UL, {int(s[3])}UL, 0UL, 0UL, {int(i0[0])}UL, {int(i1[0])}UL, "
            f"0, 0, 0U, 0U, 0U, 0U, {{{v}}}, {{{out}}}}}")


def _fetch(tables: Tables, prefix: str) -> str:
    """The body of ``PREFIX_fetch``, one block per joint (each reads its own table)."""
    P = prefix.upper()
    lines = []
    for k, joint in enumerate(tables.joints):
        lines += [f"    v = {prefix}_cur.v[{k}];", "    if (shift) {",
                  "        v[0] = v[1];", "        v[2] = v[3];", "        v[4] = v[5];", "    } else {",
                  f"        row0 = {P}_ROW({prefix}_{joint}, {prefix}_cur.i0);",
                  f"        v[0] = {P}_ROW_RD(row0, 0);", f"        v[2] = {P}_ROW_RD(row0, 1);",
                  f"        v[4] = {P}_ROW_RD(row0, 2);", "    }",
                  f"    row1 = {P}_ROW({prefix}_{joint}, {prefix}_cur.i1);",
                  f"    v[1] = {P}_ROW_RD(row1, 0);", f"    v[3] = {P}_ROW_RD(row1, 1);", f"    v[5] = {P}_ROW_RD(row1, 2);"]
    return "\n".join(lines)


def _hold(tables: Tables, prefix: str) -> str:
    P = prefix.upper()
    return "\n".join(f"    if (joint == {k}) {{\n        *q = {P}_REST_Q_{j.upper()};\n    }}"
                     for k, j in enumerate(tables.joints))


def source_text(tables: Tables, info: dict[str, Any], prefix: str = DEFAULT_PREFIX,
                target: Target | None = None) -> str:
    """``trajectory.c``: the tables, the program, the weights and ``PREFIX_eval``."""
    P = prefix.upper()
    w = tables.weights
    parts = ["/* trajectory.c: generated by elltio " + str(info.get("software_version", "")) + ", do not edit. */",
             '#include "trajectory.h"', _fill(csrc.READS, prefix)]
    for k, joint in enumerate(tables.joints):
        rows = ",\n".join("    {" + ", ".join(_int16(int(x)) for x in tables.data[k, :, i]) + "}"
                          for i in range(tables.n_samples))
        parts += [f"const short {prefix}_{joint}[{P}_N_SAMPLES][3] {P}_FLASH = {{", rows, "};", ""]
    parts.append(f"const {prefix}_run {prefix}_program[{P}_N_RUNS] {P}_FLASH = {{")
    parts.append(",\n".join(f"    {{{int(r[0])}UL, {int(r[1])}UL, {int(r[2])}UL, {int(r[3])}UL}} /* {KINDS[int(r[0])]} */"
                            for r in tables.segments))
    starts = np.concatenate([[0], np.cumsum(tables.run_ticks)])
    parts += ["};", "", "/* First tick of each run, and the total. */",
              f"static const {prefix}_u32 {prefix}_run_tick[{P}_N_RUNS + 1] {P}_FLASH = {{",
              "    " + ", ".join(f"{int(t)}UL" for t in starts), "};", "",
              "/* Weights per phase: W01, W10, -W11, WL (see elltio.export.firmware.tables); in RAM on AVR. */",
              f"static const unsigned short {prefix}_weight[4 * {P}_DECIMATION] = {{",
              "    " + _rows([x for row in zip(w.w01, w.w10, [-v for v in w.w11], w.wl) for x in row], "    "), "};"]
    body = (_fill(csrc.EVAL, prefix).replace("@CURSOR0@", _cursor0(tables, prefix))
            .replace("@FETCH@", _fetch(tables, prefix)).replace("@HOLD@", _hold(tables, prefix)))
    parts.append(body)
    return "\n".join(parts)


def reader_header_text(prefix: str = DEFAULT_PREFIX) -> str:
    """``trajectory_bin.h``: the reader of ``trajectory.bin`` (independent of the tables)."""
    P = prefix.upper()
    return "\n".join([
        "/* trajectory_bin.h: reader of trajectory.bin (layout: elltio.export.firmware.binfmt), C89.",
        " * Generated by elltio, do not edit. Reads the little-endian fields byte by byte (any host). */",
        f"#ifndef {P}_BIN_H", f"#define {P}_BIN_H", _types(prefix).strip("\n"), "",
        "#ifdef __cplusplus", 'extern "C" {', "#endif", _fill(creader.READER_H, prefix).rstrip("\n"),
        "", "#ifdef __cplusplus", "}", "#endif", f"#endif /* {P}_BIN_H */", ""])


def reader_source_text(prefix: str = DEFAULT_PREFIX) -> str:
    """``trajectory_bin.c``: open (with the CRC and consistency checks), runs, values."""
    return ("/* trajectory_bin.c: generated by elltio, do not edit. */\n#include \"trajectory_bin.h\"\n"
            + _fill(creader.READER_C, prefix))


def c_files(tables: Tables, info: dict[str, Any], prefix: str = DEFAULT_PREFIX,
            target: str | Target | None = None) -> dict[str, str]:
    """The four C files' text from the tables and the generator options.

    Parameters
    ----------
    tables
        The tables (e.g. read back from ``trajectory.bin``).
    info
        ``software_version`` and ``quantisation_bound`` (as in ``trajectory.json``).
    prefix, target
        The options recorded in ``trajectory.json`` under ``c_options``.
    """
    prefix = check_prefix(prefix)
    tgt = target if isinstance(target, Target) else get_target(target)
    return {
        "trajectory.h": header_text(tables, info, prefix, tgt),
        "trajectory.c": source_text(tables, info, prefix, tgt),
        "trajectory_bin.h": reader_header_text(prefix),
        "trajectory_bin.c": reader_source_text(prefix),
    }
