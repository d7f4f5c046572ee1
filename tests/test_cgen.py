"""The generated C on the host: strict C89, bit for bit as the Python model, prefixes, the reader."""

import re
import shutil
import subprocess

import numpy as np
import pytest

from elltio.export.firmware.binfmt import HEADER_SIZE, read_bin, to_bytes
from elltio.export.firmware.cgen import c_files
from elltio.export.routine.build import build_routine
from elltio.export.routine.motion import motion_limits
from elltio.export.firmware.tables import build_tables, evaluate_ticks, sample_times
from elltio.fitting.model import PAPER_EXERCISES

GCC, GXX = shutil.which("gcc"), shutil.which("g++")
FLAGS = ["-std=c89", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wconversion"]


@pytest.fixture(autouse=True)
def _gcc_is_required():
    """The exported C is tested by compiling it: without gcc these tests fail, never skip."""
    if GCC is None or GXX is None:
        pytest.fail("gcc and g++ are required to test the generated C (apt-get install gcc g++)")


PROGRAM = r"""
#include <stdio.h>
#include "trajectory.h"

int main(void)
{
    long tick;
    long q;
    long qd;
    long qdd;
    int joint;
    int rc;
    while (scanf("%ld", &tick) == 1) {
        for (joint = 0; joint < ELLTIO_TRAJ_N_JOINTS; ++joint) {
            rc = elltio_traj_eval(joint, tick, &q, &qd, &qdd);
            printf("%ld %d %d %ld %ld %ld\n", tick, joint, rc, q, qd, qdd);
        }
    }
    return 0;
}
"""


def _write(tmp_path, tables, bound=None, prefix="elltio_traj", target=None):
    info = {"software_version": "test", "quantisation_bound": bound or {}}
    for name, text in c_files(tables, info, prefix=prefix, target=target).items():
        (tmp_path / name).write_text(text)


def _build(tmp_path, tables, bound):
    _write(tmp_path, tables, bound)
    (tmp_path / "main.c").write_text(PROGRAM)
    exe = tmp_path / "traj"
    subprocess.run([GCC, *FLAGS, "-O2", "main.c", "trajectory.c", "-o", str(exe)], cwd=tmp_path, check=True,
                   capture_output=True)
    return exe


def interesting_ticks(routine, tables, seed, n_random=4000):
    """Every table point, every run and repetition boundary (and its neighbours), random ticks."""
    at_samples = np.round(sample_times(routine) * tables.control_rate_hz).astype(np.int64)
    ends = np.cumsum(tables.run_ticks)
    reps = []
    t0 = 0
    for row, span in zip(tables.segments, tables.run_ticks):
        step = int(row[2]) * tables.decimation
        reps.extend(range(t0, t0 + int(span) + 1, step))
        t0 += int(span)
    boundaries = np.concatenate([ends - 1, ends, ends + 1, np.array(reps), np.array(reps) - 1])
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, tables.total_ticks + 50, size=n_random)
    ticks = np.unique(np.concatenate([at_samples, boundaries, rand, [0, tables.total_ticks + 10**6]]))
    return ticks[ticks >= 0]


@pytest.mark.parametrize("rate", [100, 40])
def test_c_equals_python_bit_for_bit_in_any_order_and_stays_within_the_bound(tmp_path, rate):
    routine = build_routine(PAPER_EXERCISES["exercise2"], motion_limits(), repetitions=2, sets=2, rest_s=6.0,
                            rate_hz=rate)
    tables, bound = build_tables(routine, 1000)
    exe = _build(tmp_path, tables, bound)
    ticks = interesting_ticks(routine, tables, seed=rate)
    rng = np.random.default_rng(rate)
    # consecutive ticks (the cursor steps), then the same ticks shuffled (every call a jump)
    order = np.concatenate([np.arange(tables.total_ticks + 5), rng.permutation(ticks)])
    out = subprocess.run([str(exe)], input="\n".join(map(str, order)) + "\n", capture_output=True, text=True,
                         check=True).stdout
    got = np.array([line.split() for line in out.splitlines()], dtype=np.int64)
    assert got.shape == (2 * order.size, 6)
    cont = routine.continuous(order / 1000.0)
    for k, joint in enumerate(tables.joints):
        rows = got[got[:, 1] == k]
        assert np.array_equal(rows[:, 0], order)
        assert np.array_equal(rows[:, 2], (order >= tables.total_ticks).astype(np.int64))
        for level, want in enumerate(evaluate_ticks(tables, k, order)):
            assert np.array_equal(rows[:, 3 + level], want)
        for level, key in enumerate(("q_rad", "qd_rad_s", "qdd_rad_s2")):
            si = rows[:, 3 + level] * tables.scales.lsb[level]
            assert np.max(np.abs(si - cont[joint][level])) <= bound[joint][key]


@pytest.fixture(scope="module")
def small():
    routine = build_routine(PAPER_EXERCISES["exercise2"], motion_limits(), repetitions=1)
    tables, bound = build_tables(routine, 1000)
    return routine, tables, bound


def test_bad_arguments_write_the_documented_safe_hold(tmp_path, small):
    _, tables, _ = small
    _write(tmp_path, tables)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "trajectory.h"\nint main(void)\n{\n'
        '    long q = 7L, qd = 7L, qdd = 7L;\n    int rc;\n'
        '    elltio_traj_eval(0, 1500L, &q, &qd, &qdd);\n'
        '    rc = elltio_traj_eval(0, -5L, &q, &qd, &qdd);\n    printf("%d %ld %ld %ld\\n", rc, q, qd, qdd);\n'
        '    q = qd = qdd = 7L;\n    rc = elltio_traj_eval(2, 10L, &q, &qd, &qdd);\n'
        '    printf("%d %ld %ld %ld\\n", rc, q, qd, qdd);\n'
        '    q = qd = qdd = 7L;\n    rc = elltio_traj_eval(-1, 10L, &q, &qd, &qdd);\n'
        '    printf("%d %ld %ld %ld\\n", rc, q, qd, qdd);\n'
        '    printf("%d\\n", elltio_traj_eval(1, 10L, &q, 0, &qdd));\n'
        '    printf("%ld\\n", (long)ELLTIO_TRAJ_REST_Q_ANKLE);\n    return 0;\n}\n'
    )
    subprocess.run([GCC, *FLAGS, "main.c", "trajectory.c", "-o", "t"], cwd=tmp_path, check=True, capture_output=True)
    lines = subprocess.run([str(tmp_path / "t")], capture_output=True, text=True, check=True).stdout.splitlines()
    rest_knee = int(tables.data[0, 0, tables.segments[-1, 1] + tables.segments[-1, 2] - 1])
    assert lines[0].split() == ["-1", str(rest_knee), "0", "0"]  # the rest pose, not motion
    assert lines[1].split() == ["-1", "0", "0", "0"] and lines[2].split() == ["-1", "0", "0", "0"]
    assert lines[3] == "-1"
    header = (tmp_path / "trajectory.h").read_text()
    assert "#define ELLTIO_TRAJ_Q_SHIFT 14" in header and "value / 2^14" in header
    assert "//" not in (tmp_path / "trajectory.c").read_text()


def _external_symbols(obj):
    out = subprocess.run(["nm", "-g", "--defined-only", str(obj)], check=True, capture_output=True, text=True).stdout
    return [line.split()[-1] for line in out.splitlines() if line.strip()]


def test_two_exports_with_their_prefixes_link_into_one_program_also_from_cpp(tmp_path, small):
    _, tables, _ = small
    other = build_tables(build_routine(PAPER_EXERCISES["exercise1"], motion_limits(), repetitions=1, rate_hz=25),
                         1000)[0]
    for prefix, tab in (("knee_a", tables), ("ankle_b", other)):
        d = tmp_path / prefix
        d.mkdir()
        _write(d, tab, prefix=prefix)
        subprocess.run([GCC, *FLAGS, "-c", "trajectory.c", "-o", f"{prefix}.o"], cwd=d, check=True, capture_output=True)
        subprocess.run([GCC, *FLAGS, "-c", "trajectory_bin.c", "-o", f"{prefix}_bin.o"], cwd=d, check=True,
                       capture_output=True)
        header = (d / "trajectory.h").read_text()
        defines = re.findall(r"^#\s*define\s+(\w+)", header, flags=re.M)
        assert defines and all(n.startswith(prefix.upper() + "_") for n in defines), defines
        assert f"#ifndef {prefix.upper()}_H" in header and 'extern "C" {' in header
        for obj in (d / f"{prefix}.o", d / f"{prefix}_bin.o"):
            assert all(s.startswith(prefix + "_") for s in _external_symbols(obj)), _external_symbols(obj)
    (tmp_path / "main.cpp").write_text(
        '#include <cstdio>\n#include "knee_a/trajectory.h"\n#include "knee_a/trajectory_bin.h"\n'
        '#include "ankle_b/trajectory.h"\n#include "ankle_b/trajectory_bin.h"\n'
        'int main() {\n    long q, qd, qdd, r, rd, rdd;\n'
        '    int a = knee_a_eval(0, 1234L, &q, &qd, &qdd);\n    int b = ankle_b_eval(0, 1234L, &r, &rd, &rdd);\n'
        '    std::printf("%d %d %ld %ld %ld %ld %ld %ld\\n", a, b, q, qd, qdd, r, rd, rdd);\n    return 0;\n}\n')
    objs = [str(tmp_path / p / f"{p}{s}.o") for p in ("knee_a", "ankle_b") for s in ("", "_bin")]
    subprocess.run([GXX, "-Wall", "-Wextra", "-Werror", "main.cpp", *objs, "-o", "both"], cwd=tmp_path, check=True,
                   capture_output=True)
    got = subprocess.run([str(tmp_path / "both")], capture_output=True, text=True, check=True).stdout.split()
    want = [int(v[0]) for v in evaluate_ticks(tables, 0, np.array([1234]))]
    want2 = [int(v[0]) for v in evaluate_ticks(other, 0, np.array([1234]))]
    assert got == ["0", "0", *map(str, want), *map(str, want2)]


READER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "trajectory.h"
#include "trajectory_bin.h"

static const void *elltio_traj_program_bytes(void)
{
    return (const void *)elltio_traj_program;
}

int main(int argc, char **argv)
{
    static unsigned char buf[1 << 20];
    elltio_traj_bin bin;
    elltio_traj_run run;
    FILE *f = fopen(argv[argc - 1], "rb");
    unsigned long n = (unsigned long)fread(buf, 1, sizeof buf, f);
    int rc = elltio_traj_bin_open(&bin, buf, (elltio_traj_u32)n);
    unsigned s, k, lv;
    unsigned long i, sum = 0UL;
    fclose(f);
    printf("rc %d\n", rc);
    if (rc != ELLTIO_TRAJ_BIN_OK) {
        return 0;
    }
    /* the run struct of the headers is the file's run layout (little-endian host) */
    if (sizeof(elltio_traj_run) != 16U || memcmp(buf + 48, elltio_traj_program_bytes(), 16U * bin.n_runs) != 0) {
        printf("layout differs\n");
        return 0;
    }
    printf("head %u %u %lu %lu %lu %u %u %u %u %u %lu %lu\n", bin.n_joints, bin.n_runs, (unsigned long)bin.n_samples,
           (unsigned long)bin.table_rate_hz, (unsigned long)bin.control_rate_hz, bin.shifts[0], bin.shifts[1],
           bin.shifts[2], bin.sets, bin.repetitions_per_set, (unsigned long)bin.rest_ticks,
           (unsigned long)bin.total_ticks);
    for (s = 0U; s < bin.n_runs; ++s) {
        elltio_traj_bin_run(&bin, s, &run);
        printf("run %lu %lu %lu %lu\n", (unsigned long)run.kind, (unsigned long)run.start,
               (unsigned long)run.length, (unsigned long)run.repeats);
    }
    for (k = 0U; k < bin.n_joints; ++k) {
        for (lv = 0U; lv < 3U; ++lv) {
            for (i = 0UL; i < bin.n_samples; ++i) {
                printf("%d\n", elltio_traj_bin_value(&bin, k, lv, (elltio_traj_u32)i));
            }
        }
    }
    (void)sum;
    return 0;
}
"""


def test_the_c_reader_agrees_with_the_python_reader_and_refuses_a_damaged_file(tmp_path, small):
    _, tables, _ = small
    _write(tmp_path, tables)
    (tmp_path / "reader.c").write_text(READER)
    subprocess.run([GCC, *FLAGS, "reader.c", "trajectory_bin.c", "trajectory.c", "-o", "reader"], cwd=tmp_path, check=True,
                   capture_output=True)
    blob = to_bytes(tables)
    good = tmp_path / "trajectory.bin"
    good.write_bytes(blob)
    lines = subprocess.run([str(tmp_path / "reader"), str(good)], capture_output=True, text=True,
                           check=True).stdout.splitlines()
    back = read_bin(good)
    st = back.structure
    assert lines[0] == "rc 0" and "layout differs" not in lines
    assert lines[1].split()[1:] == [str(v) for v in (
        len(back.joints), len(back.segments), back.n_samples, back.table_rate_hz, back.control_rate_hz,
        *back.scales.shifts, st["sets"], st["repetitions_per_set"], st["rest_ticks"], back.total_ticks)]
    runs = [list(map(int, ln.split()[1:])) for ln in lines[2:2 + len(back.segments)]]
    assert runs == back.segments.tolist()
    values = np.array(lines[2 + len(back.segments):], dtype=np.int64)
    assert np.array_equal(values, back.data.reshape(-1))
    cases = {"-5": len(blob) // 2, "-2": 1}  # a flipped table byte: CRC; the magic
    for want, offset in cases.items():
        bad = bytearray(blob)
        bad[offset] ^= 0x10
        (tmp_path / "bad.bin").write_bytes(bytes(bad))
        out = subprocess.run([str(tmp_path / "reader"), str(tmp_path / "bad.bin")], capture_output=True, text=True,
                             check=True).stdout
        assert out.splitlines()[0] == f"rc {want}"
    for want, data in (("-4", blob[:-10]), ("-1", blob[:HEADER_SIZE])):
        (tmp_path / "bad.bin").write_bytes(data)
        out = subprocess.run([str(tmp_path / "reader"), str(tmp_path / "bad.bin")], capture_output=True, text=True,
                             check=True).stdout
        assert out.splitlines()[0] == f"rc {want}"
