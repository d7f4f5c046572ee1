"""C templates of the generated files (``@p@``: the C prefix, ``@P@``: the same in capitals).

The evaluation mirrors :mod:`elltio.export.firmware.tables` and
:mod:`elltio.export.firmware.interp` line for line; the reader mirrors
:func:`elltio.export.firmware.binfmt.from_bytes`.
"""

#: The design of the evaluation, as the header states it.
DESIGN = r"""
 * Evaluation, made for a 1 kHz loop on an 8-bit CPU:
 *  - No division on the path of consecutive ticks. The Hermite basis is tabulated per
 *    tick of a sample interval (@P@_DECIMATION phases x 4 int16 weights in flash);
 *    each level is two or three products with a 16-bit factor and constant shifts.
 *  - One cursor, shared by every joint, caches the position in the program (run,
 *    repetition, sample, phase and the phase's weights). The second joint at the
 *    same tick reuses it as it is; the next tick advances it by one step; it starts
 *    at tick 0, so the first tick costs no search.
 *  - Any other tick (a jump, backwards or forwards) re-seeks the cursor from the
 *    run start ticks (one scan of the runs and a few divisions): it costs more,
 *    never changes a value. Every value is a function of (joint, tick) alone.
 *  - The cursor is one static object: call @p@_eval from one context only (the
 *    control loop), not from an interrupt and the main loop at once.
 * Returns 0 during the routine, 1 at or after its end (the rest pose, held), -1 on
 * an error: a bad joint or a negative tick. On an error the safe hold is written:
 * q = the joint's rest pose (@P@_REST_Q_<JOINT>; 0 for an unknown joint), qd = 0,
 * qdd = 0. With a null pointer nothing can be written: -1 and the others are held.
"""

TYPES = r"""
#include <limits.h>
#ifndef @P@_TYPES_DEFINED
#define @P@_TYPES_DEFINED
#if SHRT_MAX != 32767
#error "@p@: short must be 16 bits"
#endif
/* Fixed-width unsigned 32-bit word (C89 has no stdint.h). */
#if UINT_MAX == 0xFFFFFFFFUL
typedef unsigned int @p@_u32;
#elif ULONG_MAX == 0xFFFFFFFFUL
typedef unsigned long @p@_u32;
#else
#error "@p@: no 32-bit unsigned type"
#endif
/* One run of the program: `length` samples from `start`, played `repeats` times.
   Same layout as a run of trajectory.bin (four little-endian u32, 16 bytes). */
typedef struct {
    @p@_u32 kind;
    @p@_u32 start;
    @p@_u32 length;
    @p@_u32 repeats;
} @p@_run;
#endif
"""

PLACEMENT = {
    "flash-avr": r"""
#ifndef __AVR__
#error "@p@: exported for --target avr; export for the portable target to build elsewhere"
#endif
#include <avr/pgmspace.h>
#define @P@_IN_FLASH 1
#define @P@_FLASH PROGMEM
""",
    "portable": r"""
#if defined(__AVR__)
#include <avr/pgmspace.h>
#define @P@_IN_FLASH 1
#define @P@_FLASH PROGMEM
#else
#define @P@_IN_FLASH 0
#define @P@_FLASH
#endif
""",
    "const": r"""
#define @P@_IN_FLASH 0
#define @P@_FLASH
""",
}

READS = r"""
#if @P@_IN_FLASH
/* Far reads: the tables may lie anywhere in flash (above 64 KiB too). */
#define @P@_RD16(tbl, i) ((short)pgm_read_word_far(pgm_get_far_address(tbl) + 2UL * (unsigned long)(i)))
#define @P@_RD32(tbl, i) ((@p@_u32)pgm_read_dword_far(pgm_get_far_address(tbl) + 4UL * (unsigned long)(i)))
#define @P@_RUN_FIELD(s, f) \
    ((@p@_u32)pgm_read_dword_far(pgm_get_far_address(@p@_program) + 16UL * (unsigned long)(s) + 4UL * (f)))
#else
#define @P@_RD16(tbl, i) ((tbl)[i])
#define @P@_RD32(tbl, i) ((tbl)[i])
#define @P@_RUN_FIELD(s, f) ((f) == 1 ? @p@_program[s].start : (f) == 2 ? @p@_program[s].length : @p@_program[s].repeats)
#endif
/* n / 2^k rounded half away from zero, k >= 1, with non-negative operands only. */
#define @P@_RSH(n, k) ((n) >= 0L ? (((n) + (1L << ((k) - 1))) >> (k)) : -(((-(n)) + (1L << ((k) - 1))) >> (k)))
"""

EVAL = r"""
/* The cursor (see trajectory.h): where tick `tick` is in the program. */
static struct @p@_cursor_s {
    long tick;
    @p@_u32 start, length, repeats; /* the current run */
    @p@_u32 idx, rep;               /* sample within the run, repetition */
    @p@_u32 i0, i1;                 /* the sample and the one played after it */
    int run;                         /* @P@_N_RUNS: at or past the end */
    int j;                           /* phase 0..@P@_DECIMATION-1 */
    short w01, w10, w11, wl;         /* the phase's weights */
} @p@_cur = @CURSOR0@;

static void @p@_weights(void)
{
    @p@_cur.w01 = @P@_RD16(@p@_w01, @p@_cur.j);
    @p@_cur.w10 = @P@_RD16(@p@_w10, @p@_cur.j);
    @p@_cur.w11 = @P@_RD16(@p@_w11, @p@_cur.j);
    @p@_cur.wl = @P@_RD16(@p@_wl, @p@_cur.j);
}

static void @p@_load_run(void)
{
    @p@_cur.start = @P@_RUN_FIELD(@p@_cur.run, 1);
    @p@_cur.length = @P@_RUN_FIELD(@p@_cur.run, 2);
    @p@_cur.repeats = @P@_RUN_FIELD(@p@_cur.run, 3);
}

/* i0 from the run and sample; i1: the next sample, the run's first while repetitions
   remain, else the next run's first, else itself. */
static void @p@_pair(void)
{
    @p@_cur.i0 = @p@_cur.start + @p@_cur.idx;
    if (@p@_cur.idx + 1UL < @p@_cur.length) {
        @p@_cur.i1 = @p@_cur.i0 + 1UL;
    } else if (@p@_cur.rep + 1UL < @p@_cur.repeats) {
        @p@_cur.i1 = @p@_cur.start;
    } else if (@p@_cur.run + 1 < @P@_N_RUNS) {
        @p@_cur.i1 = @P@_RUN_FIELD(@p@_cur.run + 1, 1);
    } else {
        @p@_cur.i1 = @p@_cur.i0;
    }
}

static void @p@_at_end(void)
{
    @p@_cur.run = @P@_N_RUNS;
    @p@_cur.i0 = @P@_FINAL_SAMPLE;
    @p@_cur.i1 = @P@_FINAL_SAMPLE;
    @p@_cur.j = 0;
    @p@_cur.w01 = 0;
    @p@_cur.w10 = 0;
    @p@_cur.w11 = 0;
    @p@_cur.wl = 0;
}

/* The next tick: one step, no search, no division. */
static void @p@_step(void)
{
    ++@p@_cur.tick;
    if (@p@_cur.run >= @P@_N_RUNS) {
        return;
    }
    if (++@p@_cur.j < @P@_DECIMATION) {
        @p@_weights();
        return;
    }
    @p@_cur.j = 0;
    @p@_cur.w01 = 0;
    @p@_cur.w10 = 0;
    @p@_cur.w11 = 0;
    @p@_cur.wl = 0;
    if (++@p@_cur.idx >= @p@_cur.length) {
        @p@_cur.idx = 0UL;
        if (++@p@_cur.rep >= @p@_cur.repeats) {
            @p@_cur.rep = 0UL;
            if (++@p@_cur.run >= @P@_N_RUNS) {
                @p@_at_end();
                return;
            }
            @p@_load_run();
        }
    }
    @p@_pair();
}

/* Any tick: the run by its first tick, then the sample and phase (a jump). */
static void @p@_seek(long tick)
{
    @p@_u32 local;
    @p@_u32 k;
    int s = 0;
    @p@_cur.tick = tick;
    if (tick >= @P@_TOTAL_TICKS) {
        @p@_at_end();
        return;
    }
    while (@P@_RD32(@p@_run_tick, s + 1) <= (@p@_u32)tick) {
        ++s;
    }
    @p@_cur.run = s;
    @p@_load_run();
    local = (@p@_u32)tick - @P@_RD32(@p@_run_tick, s);
    k = local / (@p@_u32)@P@_DECIMATION;
    @p@_cur.j = (int)(local % (@p@_u32)@P@_DECIMATION);
    @p@_cur.rep = k / @p@_cur.length;
    @p@_cur.idx = k % @p@_cur.length;
    @p@_pair();
    @p@_weights();
}

/* Cubic Hermite of one level between samples p0, p1 with the next level's m0, m1. */
static long @p@_hermite_q(short p0, short p1, short m0, short m1)
{
    long s = (long)m0 * (long)@p@_cur.w10 + (long)m1 * (long)@p@_cur.w11;
    s = @P@_RSH(s, @P@_SH_Q);
    s += ((long)p1 - (long)p0) * (long)@p@_cur.w01;
    return (long)p0 + @P@_RSH(s, @P@_F1);
}

static long @p@_hermite_qd(short p0, short p1, short m0, short m1)
{
    long s = (long)m0 * (long)@p@_cur.w10 + (long)m1 * (long)@p@_cur.w11;
    s = @P@_RSH(s, @P@_SH_QD);
    s += ((long)p1 - (long)p0) * (long)@p@_cur.w01;
    return (long)p0 + @P@_RSH(s, @P@_F1);
}

static void @p@_hold(int joint, long *q, long *qd, long *qdd)
{
    *q = 0L;
@HOLD@
    *qd = 0L;
    *qdd = 0L;
}

int @p@_eval(int joint, long tick, long *q, long *qd, long *qdd)
{
    short v[6];
    long s;
    if (q == 0 || qd == 0 || qdd == 0) {
        return -1;
    }
    if (joint < 0 || joint >= @P@_N_JOINTS || tick < 0L) {
        @p@_hold(joint, q, qd, qdd);
        return -1;
    }
    if (tick != @p@_cur.tick) {
        if (tick > @p@_cur.tick && tick - @p@_cur.tick == 1L) {
            @p@_step();
        } else {
            @p@_seek(tick);
        }
    }
    switch (joint) {
@FETCH@
    }
    *q = @p@_hermite_q(v[0], v[1], v[2], v[3]);
    *qd = @p@_hermite_qd(v[2], v[3], v[4], v[5]);
    s = ((long)v[5] - (long)v[4]) * (long)@p@_cur.wl;
    *qdd = (long)v[4] + @P@_RSH(s, @P@_FL);
    return @p@_cur.run >= @P@_N_RUNS ? 1 : 0;
}
"""

READER_H = r"""
/* The result of @p@_bin_open: 0, or one of these (negative). */
#define @P@_BIN_OK 0
#define @P@_BIN_ESHORT (-1)   /* shorter than a header and a CRC */
#define @P@_BIN_EMAGIC (-2)   /* not "ELLTIOTB" */
#define @P@_BIN_EVERSION (-3) /* another format version or header size */
#define @P@_BIN_ESIZE (-4)    /* length differs from the one the header announces */
#define @P@_BIN_ECRC (-5)     /* CRC-32 mismatch: a damaged file */
#define @P@_BIN_EHEADER (-6)  /* inconsistent header (counts, rates, shifts, joint codes) */
#define @P@_BIN_EPROGRAM (-7) /* a run outside the tables, or a wrong total of ticks */

/* A checked trajectory.bin held in memory (the bytes stay where the caller keeps them). */
typedef struct {
    const unsigned char *data;
    @p@_u32 size;
    unsigned n_joints;
    unsigned n_runs;
    @p@_u32 n_samples;
    @p@_u32 table_rate_hz;
    @p@_u32 control_rate_hz;
    unsigned shifts[3];          /* q, qd, qdd: value = int * 2^-shift */
    unsigned sets;
    unsigned repetitions_per_set;
    @p@_u32 rest_ticks;
    @p@_u32 total_ticks;
    unsigned joint_codes[4];     /* 1 knee, 2 ankle */
} @p@_bin;

/* CRC-32 (the zlib polynomial) of n bytes. */
@p@_u32 @p@_bin_crc32(const unsigned char *data, @p@_u32 n);
/* Check `size` bytes of a trajectory.bin and fill `bin`; returns @P@_BIN_OK or an error. */
int @p@_bin_open(@p@_bin *bin, const unsigned char *data, @p@_u32 size);
/* Run `s` (0..n_runs-1) of an opened file. */
void @p@_bin_run(const @p@_bin *bin, unsigned s, @p@_run *run);
/* Table value of `joint`, `level` (0 q, 1 qd, 2 qdd), sample `i` of an opened file. */
short @p@_bin_value(const @p@_bin *bin, unsigned joint, unsigned level, @p@_u32 i);
"""

READER_C = r"""
#define @P@_BIN_HEADER 48UL

static @p@_u32 @p@_bin_u16(const unsigned char *b)
{
    return (@p@_u32)b[0] | ((@p@_u32)b[1] << 8);
}

static @p@_u32 @p@_bin_u32(const unsigned char *b)
{
    return (@p@_u32)b[0] | ((@p@_u32)b[1] << 8) | ((@p@_u32)b[2] << 16) | ((@p@_u32)b[3] << 24);
}

@p@_u32 @p@_bin_crc32(const unsigned char *data, @p@_u32 n)
{
    @p@_u32 crc = 0xFFFFFFFFUL;
    @p@_u32 i;
    int k;
    for (i = 0UL; i < n; ++i) {
        crc ^= (@p@_u32)data[i];
        for (k = 0; k < 8; ++k) {
            crc = (crc & 1UL) ? ((crc >> 1) ^ 0xEDB88320UL) : (crc >> 1);
        }
    }
    return crc ^ 0xFFFFFFFFUL;
}

static int @p@_bin_program(@p@_bin *bin)
{
    @p@_run run;
    @p@_u32 total = 0UL;
    @p@_u32 span;
    @p@_u32 d = bin->control_rate_hz / bin->table_rate_hz;
    unsigned s;
    for (s = 0U; s < bin->n_runs; ++s) {
        @p@_bin_run(bin, s, &run);
        if (run.kind >= 9UL || run.length < 1UL || run.repeats < 1UL || run.start >= bin->n_samples
            || run.length > bin->n_samples - run.start) {
            return @P@_BIN_EPROGRAM;
        }
        if (run.repeats > 0x7FFFFFFFUL / run.length / d) {
            return @P@_BIN_EPROGRAM;
        }
        span = run.length * run.repeats * d;
        if (span > 0x7FFFFFFFUL - total) {
            return @P@_BIN_EPROGRAM;
        }
        total += span;
    }
    return total == bin->total_ticks ? @P@_BIN_OK : @P@_BIN_EPROGRAM;
}

static int @p@_bin_header(@p@_bin *bin, const unsigned char *b)
{
    unsigned k;
    bin->n_joints = (unsigned)@p@_bin_u16(b + 12);
    bin->n_runs = (unsigned)@p@_bin_u16(b + 14);
    bin->n_samples = @p@_bin_u32(b + 16);
    bin->table_rate_hz = @p@_bin_u32(b + 20);
    bin->control_rate_hz = @p@_bin_u32(b + 24);
    for (k = 0U; k < 3U; ++k) {
        bin->shifts[k] = b[28 + k];
    }
    bin->sets = (unsigned)@p@_bin_u16(b + 32);
    bin->repetitions_per_set = (unsigned)@p@_bin_u16(b + 34);
    bin->rest_ticks = @p@_bin_u32(b + 36);
    bin->total_ticks = @p@_bin_u32(b + 40);
    for (k = 0U; k < 4U; ++k) {
        bin->joint_codes[k] = b[44 + k];
    }
    return @P@_BIN_OK;
}

int @p@_bin_open(@p@_bin *bin, const unsigned char *data, @p@_u32 size)
{
    static const char magic[8] = {'E', 'L', 'L', 'T', 'I', 'O', 'T', 'B'};
    @p@_u32 expected;
    unsigned k;
    if (size < @P@_BIN_HEADER + 4UL) {
        return @P@_BIN_ESHORT;
    }
    for (k = 0U; k < 8U; ++k) {
        if (data[k] != (unsigned char)magic[k]) {
            return @P@_BIN_EMAGIC;
        }
    }
    if (@p@_bin_u16(data + 8) != 1UL || @p@_bin_u16(data + 10) != @P@_BIN_HEADER) {
        return @P@_BIN_EVERSION;
    }
    bin->data = data;
    bin->size = size;
    @p@_bin_header(bin, data);
    if (bin->n_joints > 4U || bin->n_samples > 0x7FFFFFFFUL / 6UL / 4UL) {
        return @P@_BIN_ESIZE;
    }
    expected = (@p@_u32)(@P@_BIN_HEADER + 16UL * bin->n_runs + 6UL * bin->n_joints * bin->n_samples + 4UL);
    if (size != expected) {
        return @P@_BIN_ESIZE;
    }
    if (@p@_bin_crc32(data, (@p@_u32)(size - 4UL)) != @p@_bin_u32(data + size - 4UL)) {
        return @P@_BIN_ECRC;
    }
    for (k = 0U; k < bin->n_joints; ++k) {
        if (bin->joint_codes[k] < 1U || bin->joint_codes[k] > 2U) {
            return @P@_BIN_EHEADER;
        }
    }
    if (bin->n_joints < 1U || bin->n_runs < 1U || bin->n_samples < 1UL || bin->table_rate_hz < 1UL
        || bin->control_rate_hz % bin->table_rate_hz != 0UL
        || bin->control_rate_hz / bin->table_rate_hz > 1024UL
        || bin->shifts[0] < bin->shifts[1] || bin->shifts[1] < bin->shifts[2]) {
        return @P@_BIN_EHEADER;
    }
    return @p@_bin_program(bin);
}

void @p@_bin_run(const @p@_bin *bin, unsigned s, @p@_run *run)
{
    const unsigned char *b = bin->data + @P@_BIN_HEADER + 16UL * s;
    run->kind = @p@_bin_u32(b);
    run->start = @p@_bin_u32(b + 4);
    run->length = @p@_bin_u32(b + 8);
    run->repeats = @p@_bin_u32(b + 12);
}

short @p@_bin_value(const @p@_bin *bin, unsigned joint, unsigned level, @p@_u32 i)
{
    const unsigned char *b = bin->data + @P@_BIN_HEADER + 16UL * bin->n_runs
        + 2UL * (((@p@_u32)joint * 3UL + level) * bin->n_samples + i);
    @p@_u32 u = @p@_bin_u16(b);
    return (short)(u >= 0x8000UL ? -(long)(0x10000UL - u) : (long)u);
}
"""
