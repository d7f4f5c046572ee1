"""The generated C: compiles as strict C89 and evaluates bit for bit as the Python mirror."""

import shutil
import subprocess

import numpy as np
import pytest

from elltio.export.firmware.cgen import header_text, source_text
from elltio.export.routine.motion import motion_limits
from elltio.export.routine.build import build_routine
from elltio.export.firmware.tables import build_tables, evaluate_ticks, sample_times
from elltio.fitting.model import PAPER_EXERCISES

GCC = shutil.which("gcc")
FLAGS = ["-std=c89", "-pedantic", "-Wall", "-Wextra", "-Werror"]


@pytest.fixture(autouse=True)
def _gcc_is_required():
    """The exported C is tested by compiling it: without gcc these tests fail, never skip."""
    if GCC is None:
        pytest.fail("gcc is required to test the generated C (install it: apt-get install gcc)")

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


def _build(tmp_path, tables, bound):
    info = {"software_version": "test", "quantisation_bound": bound}
    (tmp_path / "trajectory.h").write_text(header_text(tables, info))
    (tmp_path / "trajectory.c").write_text(source_text(tables, info))
    (tmp_path / "main.c").write_text(PROGRAM)
    exe = tmp_path / "traj"
    subprocess.run([GCC, *FLAGS, "-c", "trajectory.c", "-o", "trajectory.o"], cwd=tmp_path, check=True,
                   capture_output=True)
    subprocess.run([GCC, *FLAGS, "main.c", "trajectory.o", "-o", str(exe)], cwd=tmp_path, check=True,
                   capture_output=True)
    return exe


def _ticks(routine, tables, seed):
    at_samples = np.round(sample_times(routine) * tables.control_rate_hz).astype(np.int64)
    ends = np.cumsum(tables.run_ticks)
    reps = []
    t0 = 0
    for row, span in zip(tables.segments, tables.run_ticks):  # every repetition boundary
        step = int(row[2]) * tables.decimation
        reps.extend(range(t0, t0 + int(span) + 1, step))
        t0 += int(span)
    boundaries = np.concatenate([ends - 1, ends, ends + 1, np.array(reps)])
    rng = np.random.default_rng(seed)
    rand = rng.integers(0, tables.total_ticks + 50, size=4000)
    return np.unique(np.concatenate([at_samples, boundaries, rand, [0, tables.total_ticks + 10**6]]))


@pytest.mark.parametrize("rate", [100, 40])
def test_c_equals_python_bit_for_bit_and_stays_within_the_bound(tmp_path, rate):
    routine = build_routine(PAPER_EXERCISES["exercise2"], motion_limits(), repetitions=2, sets=2, rest_s=6.0,
                            rate_hz=rate)
    tables, bound = build_tables(routine, 1000)
    exe = _build(tmp_path, tables, bound)
    ticks = _ticks(routine, tables, seed=rate)
    out = subprocess.run([str(exe)], input="\n".join(map(str, ticks)) + "\n", capture_output=True, text=True,
                         check=True).stdout
    got = np.array([line.split() for line in out.splitlines()], dtype=np.int64)
    assert got.shape == (2 * ticks.size, 6)
    cont = routine.continuous(ticks / 1000.0)
    for k, joint in enumerate(tables.joints):
        rows = got[got[:, 1] == k]
        assert np.array_equal(rows[:, 0], ticks)
        assert np.array_equal(rows[:, 2], (ticks >= tables.total_ticks).astype(np.int64))
        q, qd, qdd = evaluate_ticks(tables, k, ticks)
        assert np.array_equal(rows[:, 3], q)
        assert np.array_equal(rows[:, 4], qd)
        assert np.array_equal(rows[:, 5], qdd)
        for level, key in enumerate(("q_rad", "qd_rad_s", "qdd_rad_s2")):
            si = rows[:, 3 + level] * tables.scales.lsb[level]
            assert np.max(np.abs(si - cont[joint][level])) <= bound[joint][key]


def test_bad_arguments_are_refused(tmp_path):
    routine = build_routine(PAPER_EXERCISES["exercise2"], motion_limits(), repetitions=1)
    tables, bound = build_tables(routine, 1000)
    info = {"software_version": "test", "quantisation_bound": bound}
    (tmp_path / "trajectory.h").write_text(header_text(tables, info))
    (tmp_path / "trajectory.c").write_text(source_text(tables, info))
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "trajectory.h"\nint main(void)\n{\n    long q, qd, qdd;\n'
        '    printf("%d %d %d\\n", elltio_traj_eval(2, 0L, &q, &qd, &qdd), elltio_traj_eval(-1, 0L, &q, &qd, &qdd),\n'
        '           elltio_traj_eval(0, -5L, &q, &qd, &qdd));\n    return 0;\n}\n'
    )
    subprocess.run([GCC, *FLAGS, "main.c", "trajectory.c", "-o", "t"], cwd=tmp_path, check=True, capture_output=True)
    assert subprocess.run([str(tmp_path / "t")], capture_output=True, text=True).stdout.split() == ["-1", "-1", "-1"]
    header = (tmp_path / "trajectory.h").read_text()
    assert "#define ELLTIO_TRAJ_Q_SHIFT 14" in header and "value / 2^14" in header
    assert "//" not in (tmp_path / "trajectory.c").read_text()
