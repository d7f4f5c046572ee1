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
#define @P@_ROW_T unsigned long
#define @P@_ROW(tbl, i) (pgm_get_far_address(tbl) + ((unsigned long)(i) << 2) + ((unsigned long)(i) << 1))
#define @P@_ROW_RD(row, k) ((short)pgm_read_word_far((row) + 2UL * (k)))
#define @P@_RD32(tbl, i) ((@p@_u32)pgm_read_dword_far(pgm_get_far_address(tbl) + 4UL * (unsigned long)(i)))
#define @P@_RUN_FIELD(s, f) \
    ((@p@_u32)pgm_read_dword_far(pgm_get_far_address(@p@_program) + 16UL * (unsigned long)(s) + 4UL * (f)))
#else
#define @P@_ROW_T const short *
#define @P@_ROW(tbl, i) ((tbl)[i])
#define @P@_ROW_RD(row, k) ((row)[k])
#define @P@_RD32(tbl, i) ((tbl)[i])
#define @P@_RUN_FIELD(s, f) ((f) == 1 ? @p@_program[s].start : (f) == 2 ? @p@_program[s].length : @p@_program[s].repeats)
#endif
/* The weights are read at every tick: they stay in RAM (8 bytes a phase). */
#define @P@_WEIGHT(j, k) (@p@_weight[4 * (j) + (k)])
/* r = a * b: signed 16 x unsigned 16 -> 32 bits. On an AVR with a multiplier, inline
   (Atmel AVR201: four hardware products, about 20 cycles, not a 40-cycle libgcc call). */
#if defined(__AVR__) && defined(__AVR_HAVE_MUL__)
#define @P@_MULSU(r, a, b, z) \
    __asm__("clr %1\n\t" "mulsu %B2, %B3\n\t" "movw %C0, r0\n\t" "mul %A2, %A3\n\t" "movw %A0, r0\n\t" \
            "mulsu %B2, %A3\n\t" "sbc %D0, %1\n\t" "add %B0, r0\n\t" "adc %C0, r1\n\t" "adc %D0, %1\n\t" \
            "mul %A2, %B3\n\t" "add %B0, r0\n\t" "adc %C0, r1\n\t" "adc %D0, %1\n\t" "clr __zero_reg__" \
            : "=&r"(r), "=&r"(z) : "a"(a), "a"(b))
#else
#define @P@_MULSU(r, a, b, z) ((r) = (long)(a) * (long)(b), (void)(z))
#endif
/* floor(n / 2^16 + 1/2) for |n| < 2^31 - 2^15: n + 2^31 + 2^15 in unsigned 32-bit
   arithmetic (defined for any sign), its upper half, minus 2^15. */
#define @P@_RND16(n) ((long)((@p@_u32)((@p@_u32)(n) + (@p@_u32)0x80008000UL) >> 16) - 0x8000L)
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
    unsigned short w01, w10, w11, wl; /* the phase's weights (w11: -W11) */
    short v[@P@_N_JOINTS][6];        /* per joint: q, qd, qdd at i0 and at i1 */
    long out[@P@_N_JOINTS][3];       /* per joint: q, qd, qdd at `tick` */
} @p@_cur = @CURSOR0@;

/* The samples of every joint at i1, and at i0 unless `shift`: then i0 is the previous
   i1 (a step into the next interval), whose samples the cursor holds already. */
static void @p@_fetch(int shift)
{
    @P@_ROW_T row0;
    @P@_ROW_T row1;
    short *v;
@FETCH@
}

static void @p@_weights(void)
{
    @p@_cur.w01 = @P@_WEIGHT(@p@_cur.j, 0);
    @p@_cur.w10 = @P@_WEIGHT(@p@_cur.j, 1);
    @p@_cur.w11 = @P@_WEIGHT(@p@_cur.j, 2);
    @p@_cur.wl = @P@_WEIGHT(@p@_cur.j, 3);
}

static void @p@_load_run(void)
{
    @p@_cur.start = @P@_RUN_FIELD(@p@_cur.run, 1);
    @p@_cur.length = @P@_RUN_FIELD(@p@_cur.run, 2);
    @p@_cur.repeats = @P@_RUN_FIELD(@p@_cur.run, 3);
}

/* i0 from the run and sample; i1: the next sample, the run's first while repetitions
   remain, else the next run's first, else itself. */
static void @p@_pair(int shift)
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
    @p@_fetch(shift);
}

static void @p@_phase0(void)
{
    @p@_cur.j = 0;
    @p@_cur.w01 = 0U;
    @p@_cur.w10 = 0U;
    @p@_cur.w11 = 0U;
    @p@_cur.wl = 0U;
}

static void @p@_at_end(void)
{
    @p@_cur.run = @P@_N_RUNS;
    @p@_cur.i0 = @P@_FINAL_SAMPLE;
    @p@_cur.i1 = @P@_FINAL_SAMPLE;
    @p@_phase0();
    @p@_fetch(0);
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
    @p@_phase0();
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
    @p@_pair(1);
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
    @p@_pair(0);
    @p@_weights();
}

static void @p@_hold(int joint, long *q, long *qd, long *qdd)
{
    *q = 0L;
@HOLD@
    *qd = 0L;
    *qdd = 0L;
}

/* Every joint's q, qd, qdd at the cursor: q from (q, qd), qd from (qd, qdd) by cubic
   Hermite with one rounding, qdd linear. Steps |p1 - p0| < 2^14 (checked at export),
   so each difference fits a short. */
static void @p@_outputs(void)
{
    int k;
    short d;
    long s;
    long t;
    unsigned char z = 0;
    const unsigned short w01 = @p@_cur.w01;
    const unsigned short w10 = @p@_cur.w10;
    const unsigned short w11 = @p@_cur.w11;
    const short *v;
    long *out;
    for (k = 0; k < @P@_N_JOINTS; ++k) {
        v = @p@_cur.v[k];
        out = @p@_cur.out[k];
        if (@p@_cur.j == 0) {
            /* phase 0: every weight is 0, the values are the samples (the tick that
               crosses into a new interval, run or repetition does no product) */
            out[0] = (long)v[0];
            out[1] = (long)v[2];
            out[2] = (long)v[4];
            continue;
        }
        @P@_MULSU(s, v[2], w10, z);
        @P@_MULSU(t, v[3], w11, z);
        s = (s - t) * @P@_SLOPE_MUL_Q;
        d = (short)(v[1] - v[0]);
        @P@_MULSU(t, d, w01, z);
        out[0] = (long)v[0] + @P@_RND16(s + t);
        @P@_MULSU(s, v[4], w10, z);
        @P@_MULSU(t, v[5], w11, z);
        s = (s - t) * @P@_SLOPE_MUL_QD;
        d = (short)(v[3] - v[2]);
        @P@_MULSU(t, d, w01, z);
        out[1] = (long)v[2] + @P@_RND16(s + t);
        d = (short)(v[5] - v[4]);
        @P@_MULSU(t, d, @p@_cur.wl, z);
        out[2] = (long)v[4] + @P@_RND16(t);
    }
}

/* The cursor API: move the shared cursor to `tick` (>= 0) and evaluate every joint
   there. @p@_eval calls it on the first call at a new tick; a loop may call it once
   per tick itself, then read each joint with @p@_eval at that tick. */
void @p@_goto(long tick)
{
    if (tick == @p@_cur.tick || tick < 0L) {
        return;
    }
    if (tick > @p@_cur.tick && tick - @p@_cur.tick == 1L) {
        @p@_step();
    } else {
        @p@_seek(tick);
    }
    @p@_outputs();
}

static void @p@_copy(int joint, long *q, long *qd, long *qdd)
{
    const long *out = @p@_cur.out[joint];
    *q = out[0];
    *qd = out[1];
    *qdd = out[2];
}

static int @p@_eval_slow(int joint, long tick, long *q, long *qd, long *qdd)
{
    if (q == 0 || qd == 0 || qdd == 0) {
        return -1;
    }
    if (joint < 0 || joint >= @P@_N_JOINTS || tick < 0L) {
        @p@_hold(joint, q, qd, qdd);
        return -1;
    }
    @p@_goto(tick); /* the first call at a tick evaluates every joint */
    @p@_copy(joint, q, qd, qdd);
    return @p@_cur.run >= @P@_N_RUNS ? 1 : 0;
}

int @p@_eval(int joint, long tick, long *q, long *qd, long *qdd)
{
    /* the other joints at the same tick: a copy */
    if (tick == @p@_cur.tick && joint >= 0 && joint < @P@_N_JOINTS && q != 0 && qd != 0 && qdd != 0) {
        @p@_copy(joint, q, qd, qdd);
        return @p@_cur.run >= @P@_N_RUNS ? 1 : 0;
    }
    return @p@_eval_slow(joint, tick, q, qd, qdd);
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
