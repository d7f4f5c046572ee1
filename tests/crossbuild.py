"""Cross-building the exported C and running it in emulators (used by the tests and the benchmark).

- AVR: avr-gcc ``-mmcu=atmega2560`` and simavr; cycles from Timer1 counting at the CPU clock.
- Cortex-M0: ``zig cc -target thumb-freestanding-eabi -mcpu=cortex_m0`` and unicorn;
  instructions from unicorn's block hook (each block's Thumb instructions decoded once).

A harness program evaluates every joint at each tick of a list (``ticks``), and again
at consecutive ticks 0..``n_steps``-1 as a control loop does, and reports a CRC-32 of
every (rc, q, qd, qdd) it computed, so a run is compared bit for bit with the Python
model (:func:`expected_crc`) without printing every value.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
import sys
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

STRICT = ["-std=c89", "-pedantic", "-Wall", "-Wextra", "-Werror"]
AVR_GCC, AVR_SIZE, SIMAVR = shutil.which("avr-gcc"), shutil.which("avr-size"), shutil.which("simavr")
AVR_FLAGS = ["-Os", "-DF_CPU=16000000UL"]
M0_FLAGS = ["-target", "thumb-freestanding-eabi", "-mcpu=cortex_m0", "-Os", "-ffreestanding"]


def require(*tools: str) -> None:
    """Fail (never skip) when a tool the test needs is missing."""
    import pytest

    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        pytest.fail(f"{', '.join(missing)} required (Debian: apt-get install gcc-avr avr-libc simavr)")


def expected_crc(tables_list: list, ticks: np.ndarray) -> int:
    """CRC-32 of (rc int8, q, qd, qdd int32 little-endian) per tick and joint, for each export in turn."""
    from elltio.export.firmware.tables import evaluate_ticks

    crc = 0
    ticks = np.asarray(ticks, dtype=np.int64)
    row = np.dtype([("rc", "i1"), ("q", "<i4"), ("qd", "<i4"), ("qdd", "<i4")])
    for tables in tables_list:
        out = np.zeros((ticks.size, len(tables.joints)), dtype=row)
        out["rc"] = (ticks >= tables.total_ticks)[:, None]
        for k in range(len(tables.joints)):
            out["q"][:, k], out["qd"][:, k], out["qdd"][:, k] = evaluate_ticks(tables, k, ticks)
        crc = zlib.crc32(out.tobytes(), crc)
    return crc & 0xFFFFFFFF


def _ticks_c(ticks: np.ndarray, flash: bool) -> str:
    """The tick list in chunks of at most 8,000 (one object stays below 32 KiB), and ``tick_at(i)``."""
    attr = " PROGMEM" if flash else ""
    ticks = np.asarray(ticks, dtype=np.int64) if len(ticks) else np.zeros(1, dtype=np.int64)
    chunks = [ticks[i:i + 8000] for i in range(0, len(ticks), 8000)]
    out = []
    for c, chunk in enumerate(chunks):
        body = ",\n".join(", ".join(f"{int(t)}UL" for t in chunk[i:i + 10]) for i in range(0, len(chunk), 10))
        out.append(f"static const unsigned long ticks{c}[{len(chunk)}]{attr} = {{\n{body}\n}};")
    read = ("pgm_read_dword_far(pgm_get_far_address(ticks{c}) + 4UL * (i - {start}UL))" if flash
            else "ticks{c}[i - {start}UL]")
    out.append("static unsigned long tick_at(unsigned long i)\n{")
    for c, chunk in enumerate(chunks):
        out.append(f"    if (i < {c * 8000 + len(chunk)}UL) {{ return {read.format(c=c, start=c * 8000)}; }}")
    out.append("    return 0UL;\n}")
    table = ", ".join(f"{_crc_entry(b)}UL" for b in range(256))
    out.append(f"static const unsigned long crc_table[256]{attr} = {{{table}}};")
    out.append("#define CRC_ENTRY(k) " + ("pgm_read_dword_far(pgm_get_far_address(crc_table) + 4UL * (k))"
                                         if flash else "crc_table[k]"))
    return "\n".join(out) + f"\n#define N_TICKS {len(ticks)}UL\n"


def _crc_entry(b: int) -> int:
    c = b
    for _ in range(8):
        c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
    return c


HARNESS = r"""
#include "trajectory.h"
@INCLUDES@
@TICKS@
static unsigned long crc = 0xFFFFFFFFUL;
static void crc_byte(unsigned char b)
{
    crc = (crc >> 8) ^ CRC_ENTRY((crc ^ b) & 0xFFUL);
}
static void crc_long(long v)
{
    unsigned long u = (unsigned long)v;
    crc_byte((unsigned char)(u & 0xFF));
    crc_byte((unsigned char)((u >> 8) & 0xFF));
    crc_byte((unsigned char)((u >> 16) & 0xFF));
    crc_byte((unsigned char)((u >> 24) & 0xFF));
}
@EVALS@
"""


def _evals(prefixes: list[str], n_joints: int, read_tick: str) -> str:
    """C of the two phases: the tick list (for each export), then consecutive ticks (timed)."""
    lines = ["static void run_list(void)", "{", "    unsigned long i;", "    long q, qd, qdd;", "    int joint, rc;"]
    for p in prefixes:
        lines += ["    for (i = 0UL; i < N_TICKS; ++i) {",
                  f"        for (joint = 0; joint < {n_joints}; ++joint) {{",
                  f"            rc = {p}_eval(joint, (long){read_tick}, &q, &qd, &qdd);",
                  "            crc_byte((unsigned char)(signed char)rc); crc_long(q); crc_long(qd); crc_long(qdd);",
                  "        }", "    }"]
    lines += ["}", ""]
    lines += ["static unsigned long worst, sum, first, count;",
              "static void run_steps(long t0, long n, int which)", "{", "    long t;", "    long q[4], qd[4], qdd[4];",
              "    int rc[4];", "    int k;", "    unsigned long c;",
              "    for (t = t0 > 0L ? t0 - 1L : 0L; t < t0 + n; ++t) {",
              "        if (t < t0) {  /* the jump into a window: not timed, not in the CRC */"]
    for i, p in enumerate(prefixes):
        calls = " ".join(f"{p}_eval({k}, t, &q[{k}], &qd[{k}], &qdd[{k}]);" for k in range(n_joints))
        lines += [f"            if (which == {i}) {{ {calls} }}"]
    lines += ["            continue;", "        }", "        TIMER_START();", "        switch (which) {"]
    for i, p in enumerate(prefixes):
        calls = " ".join(f"rc[{k}] = {p}_eval({k}, t, &q[{k}], &qd[{k}], &qdd[{k}]);" for k in range(n_joints))
        lines += [f"        case {i}: {calls} break;"]
    lines += ["        default: break;", "        }", "        c = TIMER_STOP();", "        if (t == 0L) { first = c; }",
              "        if (c > worst) { worst = c; }", "        sum += c;", "        ++count;",
              f"        for (k = 0; k < {n_joints}; ++k) {{",
              "            crc_byte((unsigned char)(signed char)rc[k]); crc_long(q[k]); crc_long(qd[k]); crc_long(qdd[k]);",
              "        }", "    }", "}", "",
              "static void steps_begin(void) { worst = sum = first = count = 0UL; crc = 0xFFFFFFFFUL; }",
              "static void steps_end(const char *name) { REPORT(name, worst, sum, first, count, crc ^ 0xFFFFFFFFUL); }"]
    return "\n".join(lines)


AVR_MAIN = r"""
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/interrupt.h>
#include <stdlib.h>
static void put(char c) { while (!(UCSR0A & (1 << UDRE0))) {} UDR0 = c; }
static void puts_(const char *s) { while (*s) { put(*s++); } }
static void putu(unsigned long v) { char b[12]; ultoa(v, b, 10); puts_(b); put(' '); }
static unsigned short t_start;
#define TIMER_START() (t_start = TCNT1)
#define TIMER_STOP() ((unsigned long)(unsigned short)(TCNT1 - t_start) - overhead)
static unsigned long overhead = 0UL;
#define REPORT(name, w, s, f, n, c) do { puts_("STEPS "); puts_(name); put(' '); putu(w); putu(s); putu(f); putu(n); putu(c); put('\n'); } while (0)
@BODY@
int main(void)
{
    UCSR0B = (1 << TXEN0);
    TCCR1B = 1;
    TIMER_START(); overhead = TIMER_STOP();
@STEPS@
    crc = 0xFFFFFFFFUL;
    run_list();
    puts_("CRC "); putu(crc ^ 0xFFFFFFFFUL); put('\n');
    puts_("END\n");
    cli();
    sleep_mode();
    return 0;
}
"""


@dataclass
class Steps:
    """Cost of consecutive ticks (all joints per tick): worst, mean, first tick, count."""

    worst: int
    mean: float
    first: int
    n: int
    crc: int


@dataclass
class RunResult:
    """What a harness reported: the CRC of the tick list and the cost of consecutive ticks per export."""

    crc: int
    steps: dict[str, Steps]


def _parse(text: str) -> RunResult:
    text = re.sub(r"\x1b\[[0-9;]*m", "", text)
    m = re.search(r"CRC (\d+)", text)
    if m is None or "END" not in text:
        raise AssertionError(f"harness did not finish: {text[-2000:]}")
    steps = {}
    for name, w, s, f, n, c in re.findall(r"STEPS (\S+) (\d+) (\d+) (\d+) (\d+) (\d+)", text):
        steps[name] = Steps(int(w), int(s) / max(int(n), 1), int(f), int(n), int(c))
    return RunResult(int(m.group(1)), steps)


def write_export(directory: Path, files: dict[str, str]) -> Path:
    """Write the generated C files into ``directory`` (created)."""
    directory.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (directory / name).write_text(text)
    return directory


def windows(steps: int | list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Consecutive-tick windows (first tick, count): an int n is [(0, n)]."""
    return [(0, int(steps))] if isinstance(steps, (int, np.integer)) else [(int(a), int(b)) for a, b in steps]


def window_ticks(steps: int | list[tuple[int, int]]) -> np.ndarray:
    """Every tick the windows evaluate in a row (what their CRC covers)."""
    return np.concatenate([np.arange(a, a + b) for a, b in windows(steps)])


def _step_calls(prefixes: list[str], steps: list) -> str:
    out = []
    for i, (p, st) in enumerate(zip(prefixes, steps)):
        out.append("    steps_begin();")
        out += [f"    run_steps({a}L, {b}L, {i});" for a, b in windows(st)]
        out.append(f'    steps_end("{p}");')
    return "\n".join(out)


def build_avr(work: Path, exports: list[tuple[str, Path]], ticks: np.ndarray, steps: list, n_joints: int = 2,
              mcu: str = "atmega2560") -> Path:
    """Compile each export strictly for an ATmega2560 and link a harness; returns the ELF."""
    objs = []
    for prefix, d in exports:
        obj = work / f"{prefix}.o"
        subprocess.run([AVR_GCC, *STRICT, f"-mmcu={mcu}", *AVR_FLAGS, "-c", str(d / "trajectory.c"), "-o", str(obj)], check=True,
                       capture_output=True, text=True)
        objs.append(obj)
    prefixes = [p for p, _ in exports]
    body = (HARNESS.replace("@INCLUDES@", "\n".join(f'#include "{d}/trajectory.h"' for _, d in exports[1:]))
            .replace("@TICKS@", "#include <avr/pgmspace.h>\n" + _ticks_c(ticks, True))
            .replace("@EVALS@", _evals(prefixes, n_joints, "tick_at(i)")))
    calls = _step_calls(prefixes, steps)
    (work / "main.c").write_text(AVR_MAIN.replace("@BODY@", body).replace("@STEPS@", calls))
    elf = work / "harness.elf"
    subprocess.run([AVR_GCC, f"-mmcu={mcu}", *AVR_FLAGS, "-std=gnu99", f"-I{exports[0][1]}", str(work / "main.c"), *map(str, objs),
                    "-o", str(elf)], check=True, capture_output=True, text=True)
    return elf


def run_simavr(elf: Path, timeout: float = 600.0, mcu: str = "atmega2560") -> RunResult:
    """Run a harness in simavr (16 MHz, an ATmega2560 by default) and parse its report."""
    out = subprocess.run([SIMAVR, "-m", mcu, "-f", "16000000", str(elf)], capture_output=True, text=True,
                         timeout=timeout)
    return _parse(out.stdout + out.stderr)


def avr_size(*paths: Path) -> str:
    """``avr-size`` of objects or ELFs (text, data, bss: RAM is data + bss)."""
    return subprocess.run([AVR_SIZE, *map(str, paths)], check=True, capture_output=True, text=True).stdout


def zig() -> list[str]:
    """The zig C compiler of the ``ziglang`` package."""
    return [sys.executable, "-m", "ziglang", "cc"]


M0_MAIN = r"""
volatile unsigned long results[8];
static int n_reports = 0;
void tick_mark(void) __attribute__((noinline));
void tick_mark(void) { __asm__ volatile(""); }
#define TIMER_START() tick_mark()
#define TIMER_STOP() (tick_mark(), 0UL)
#define REPORT(name, w, s, f, n, c) do { (void)(name); (void)(w); (void)(s); (void)(f); (void)(n); \
    results[1 + n_reports++] = (c); } while (0)
#ifndef USE_COMPILER_RT
/* No C library: the unsigned division helpers the seek of a jump calls (ARM EABI). */
unsigned __aeabi_uidiv(unsigned a, unsigned b)
{
    unsigned q = 0U, r = 0U;
    int i;
    for (i = 31; i >= 0; --i) {
        r = (r << 1) | ((a >> i) & 1U);
        if (r >= b) { r -= b; q |= 1U << i; }
    }
    return q;
}
unsigned long long __aeabi_uidivmod(unsigned a, unsigned b)
{
    unsigned q = __aeabi_uidiv(a, b);
    return (unsigned long long)q | ((unsigned long long)(a - q * b) << 32);
}
#endif
@BODY@
void halt(void) __attribute__((noinline));
void halt(void) { for (;;) { __asm__ volatile(""); } }
void _start(void)
{
@STEPS@
    crc = 0xFFFFFFFFUL;
    run_list();
    results[0] = crc ^ 0xFFFFFFFFUL;
    halt();
}
"""


def build_m0(work: Path, exports: list[tuple[str, Path]], ticks: np.ndarray, steps: list,
             n_joints: int = 2, compiler_rt: bool = False) -> Path:
    """Compile each export strictly for a Cortex-M0 (zig cc, Thumb) and link a bare harness."""
    objs = []
    for prefix, d in exports:
        obj = work / f"{prefix}.m0.o"
        subprocess.run([*zig(), *M0_FLAGS, *STRICT, "-c", str(d / "trajectory.c"), "-o", str(obj)], check=True,
                       capture_output=True, text=True)
        objs.append(obj)
    prefixes = [p for p, _ in exports]
    body = (HARNESS.replace("@INCLUDES@", "\n".join(f'#include "{d}/trajectory.h"' for _, d in exports[1:]))
            .replace("@TICKS@", _ticks_c(ticks, False)).replace("@EVALS@", _evals(prefixes, n_joints, "tick_at(i)")))
    calls = _step_calls(prefixes, steps)
    (work / "m0main.c").write_text(M0_MAIN.replace("@BODY@", body).replace("@STEPS@", calls))
    elf = work / "harness_m0.elf"
    libs = ["-DUSE_COMPILER_RT"] if compiler_rt else ["-nostdlib"]
    subprocess.run([*zig(), *M0_FLAGS, "-std=gnu99", *libs, "-g", f"-I{exports[0][1]}", str(work / "m0main.c"),
                    *map(str, objs), "-o", str(elf), "-Wl,-e,_start"], check=True, capture_output=True, text=True)
    return elf


def _symbols(elf: Path) -> dict[str, int]:
    out = subprocess.run(["nm", str(elf)], check=True, capture_output=True, text=True).stdout
    return {parts[2]: int(parts[0], 16) for parts in (line.split() for line in out.splitlines()) if len(parts) == 3}


def _load_segments(elf: Path) -> tuple[int, list[tuple[int, bytes, int]]]:
    blob = elf.read_bytes()
    entry, phoff = struct.unpack_from("<II", blob, 24)
    phentsize, phnum = struct.unpack_from("<HH", blob, 42)
    segs = []
    for i in range(phnum):
        ptype, off, vaddr, _, filesz, memsz, _, _ = struct.unpack_from("<8I", blob, phoff + i * phentsize)
        if ptype == 1 and memsz:
            segs.append((vaddr, blob[off:off + filesz], memsz))
    return entry, segs


def run_unicorn(elf: Path, count_instructions: bool = False, max_ticks_counted: int = 0) -> tuple[list[int], list[int]]:
    """Run a Cortex-M0 harness in unicorn; returns (results words, instructions between tick marks).

    With ``count_instructions`` a block hook counts the Thumb instructions executed
    (each block's 16- and 32-bit encodings decoded once) and records the count at
    every ``tick_mark`` call: the difference of consecutive marks of a tick is its cost.
    """
    from unicorn import UC_ARCH_ARM, UC_HOOK_BLOCK, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
    from unicorn.arm_const import UC_ARM_REG_SP

    entry, segs = _load_segments(elf)
    syms = _symbols(elf)
    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    lo = min(v for v, _, _ in segs) & ~0xFFFF
    hi = (max(v + m for v, _, m in segs) + 0xFFFF) & ~0xFFFF
    uc.mem_map(lo, hi - lo)
    for vaddr, data, _ in segs:
        uc.mem_write(vaddr, data)
    stack = 0x0800_0000
    uc.mem_map(stack - 0x10000, 0x10000)
    uc.reg_write(UC_ARM_REG_SP, stack - 16)
    marks: list[int] = []
    if count_instructions:
        count = [0]
        cache: dict[tuple[int, int], int] = {}
        mark = syms["tick_mark"] & ~1

        def block(u, address, size, _data):  # noqa: ANN001
            key = (address, size)
            n = cache.get(key)
            if n is None:
                code, n, i = bytes(u.mem_read(address, size)), 0, 0
                while i < size:
                    hw = code[i] | (code[i + 1] << 8)
                    i += 4 if (hw >> 11) in (0b11101, 0b11110, 0b11111) else 2
                    n += 1
                cache[key] = n
            if address == mark and len(marks) < 2 * max_ticks_counted:
                marks.append(count[0])
            count[0] += n

        uc.hook_add(UC_HOOK_BLOCK, block)
    uc.emu_start(entry | 1, syms["halt"] & ~1, timeout=0, count=0)
    words = struct.unpack("<8I", bytes(uc.mem_read(syms["results"], 32)))
    costs = [marks[i + 1] - marks[i] for i in range(0, len(marks) - 1, 2)]
    return list(words), costs
