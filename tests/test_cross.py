"""The generated C on the paper's class of hardware: an ATmega2560 (simavr) and a Cortex-M0 (unicorn).

Compiled with -std=c89 -pedantic -Wall -Wextra -Werror by avr-gcc (16-bit int) and by
zig cc for Thumb; run in the emulators bit for bit as the Python model at every table
point, every run boundary, random ticks (in random order: jumps) and every tick of a
routine in a row (as a control loop calls it). The cycle budget of the 1 kHz loop is
checked on the emulated AVR (cycles are counted, not timed: deterministic).
"""

import re

import numpy as np
import pytest

import crossbuild as cb
from elltio.export.exporter import build_planned_routine
from elltio.export.firmware.cgen import c_files
from elltio.export.firmware.tables import build_tables
from elltio.export.firmware.targets import get_target
from elltio.export.routine.build import build_routine
from elltio.export.routine.motion import motion_limits
from elltio.fitting.model import PAPER_EXERCISES
from test_cgen import interesting_ticks

#: The paper's prescriptions (repetitions per set, sets, rest s).
PAPER = {"exercise1": (15, 3, 30.0), "exercise2": (3, 3, 10.0)}
BUDGET_CYCLES = 1600  # both joints, one tick, 16 MHz AVR: 10 % of the 1 ms period


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """Exercise 2, 2 x 2 repetitions at 40 Hz (25 ticks a sample): the whole routine fits a test."""
    routine = build_routine(PAPER_EXERCISES["exercise2"], motion_limits(), repetitions=2, sets=2, rest_s=6.0,
                            rate_hz=40)
    tables, _ = build_tables(routine, 1000)
    rng = np.random.default_rng(14)
    ticks = rng.permutation(interesting_ticks(routine, tables, seed=14, n_random=1500))
    return routine, tables, ticks, tmp_path_factory.mktemp("small")


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """Both paper exercises as the exporter plans them for the AVR (prefixes ex1, ex2)."""
    limits = motion_limits()
    out = []
    for name, (reps, sets, rest) in PAPER.items():
        routine = build_planned_routine(PAPER_EXERCISES[name], limits, repetitions=reps, sets=sets, rest_s=rest,
                                        target=get_target("avr"))
        tables, _ = build_tables(routine, limits.control_rate_hz)
        rng = np.random.default_rng(len(name))
        ticks = interesting_ticks(routine, tables, seed=len(name), n_random=500)
        out.append((name.replace("exercise", "ex"), routine, tables, rng.permutation(ticks)))
    return out, tmp_path_factory.mktemp("paper")


def test_avr_build_is_bit_identical_and_within_the_cycle_budget(small):
    cb.require("avr-gcc", "avr-size", "simavr")
    _, tables, ticks, work = small
    d = cb.write_export(work / "avr", c_files(tables, {}, target="avr"))
    n = tables.total_ticks + 10
    res = cb.run_simavr(cb.build_avr(work, [("elltio_traj", d)], ticks, [n]))
    assert res.crc == cb.expected_crc([tables], ticks)
    steps = res.steps["elltio_traj"]
    assert steps.n == n and steps.crc == cb.expected_crc([tables], np.arange(n))
    assert steps.worst <= BUDGET_CYCLES and steps.first <= BUDGET_CYCLES, steps


def test_cortex_m0_build_is_bit_identical(small):
    _, tables, ticks, work = small
    d = cb.write_export(work / "m0", c_files(tables, {}, target="cortex-m0"))
    n = tables.total_ticks + 10
    words, _ = cb.run_unicorn(cb.build_m0(work, [("elltio_traj", d)], ticks, [n]))
    assert words[0] == cb.expected_crc([tables], ticks)
    assert words[1] == cb.expected_crc([tables], np.arange(n))


def test_the_portable_default_builds_strictly_for_both_targets(small):
    cb.require("avr-gcc")
    _, tables, _, work = small
    d = cb.write_export(work / "portable", c_files(tables, {}))
    import subprocess

    subprocess.run([cb.AVR_GCC, *cb.STRICT, "-mmcu=atmega2560", *cb.AVR_FLAGS, "-c", str(d / "trajectory.c"), "-o",
                    str(work / "p.o")], check=True, capture_output=True)
    subprocess.run([cb.AVR_GCC, *cb.STRICT, "-mmcu=atmega2560", *cb.AVR_FLAGS, "-c", str(d / "trajectory_bin.c"), "-o",
                    str(work / "pb.o")], check=True, capture_output=True)
    subprocess.run([*cb.zig(), *cb.M0_FLAGS, *cb.STRICT, "-c", str(d / "trajectory.c"), "-o", str(work / "p0.o")],
                   check=True, capture_output=True)
    sizes = cb.avr_size(work / "p.o")
    text, data, bss = (int(x) for x in sizes.splitlines()[1].split()[:3])
    assert text > tables.data.size * 2  # the tables are in flash
    assert data + bss < 1024


def _ram(size_output: str) -> int:
    return sum(int(m.group(2)) + int(m.group(3)) for m in re.finditer(r"^\s*(\d+)\s+(\d+)\s+(\d+)", size_output, re.M))


def test_both_paper_exercises_link_into_one_atmega2560_firmware_bit_identical(paper):
    cb.require("avr-gcc", "avr-size", "simavr")
    exports, work = paper
    dirs = [(p, cb.write_export(work / p, c_files(t, {}, prefix=p, target="avr"))) for p, _, t, _ in exports]
    ticks = np.concatenate([tk for *_, tk in exports])
    steps = [3000, 3000]
    elf = cb.build_avr(work, dirs, ticks, steps)
    firmware = cb.avr_size(elf)  # the whole firmware, harness included: RAM = data + bss
    assert _ram(firmware) < 2048, firmware
    res = cb.run_simavr(elf)
    tables = [t for _, _, t, _ in exports]
    assert res.crc == cb.expected_crc(tables, ticks)
    for (p, _, t, _), n in zip(exports, steps):
        assert res.steps[p].crc == cb.expected_crc([t], np.arange(n))
        assert res.steps[p].worst <= BUDGET_CYCLES, (p, res.steps[p])


def test_both_paper_exercises_link_into_one_cortex_m0_program_bit_identical(paper):
    exports, work = paper
    dirs = [(p, cb.write_export(work / f"{p}_m0", c_files(t, {}, prefix=p, target="cortex-m0")))
            for p, _, t, _ in exports]
    ticks = np.concatenate([tk for *_, tk in exports])
    words, _ = cb.run_unicorn(cb.build_m0(work, dirs, ticks, [2000, 2000]))
    tables = [t for _, _, t, _ in exports]
    assert words[0] == cb.expected_crc(tables, ticks)
    assert words[1:3] == [cb.expected_crc([t], np.arange(2000)) for t in tables]
