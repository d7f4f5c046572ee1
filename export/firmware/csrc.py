"""C templates of the generated files (``@p@``: the C prefix, ``@P@``: the same in capitals).

The evaluation mirrors :mod:`elltio.export.firmware.tables` and
:mod:`elltio.export.firmware.interp` line for line (the reader: :mod:`elltio.export.firmware.creader`).
"""

#: The design of the evaluation, as the header states it.
DESIGN = r"""
 * Evaluation, made for a 1 kHz loop on an 8-bit CPU (measured on a 16 MHz ATmega2560:
 * at most about 1,400 cycles per tick for both joints, 10 % of the period is 1,600):
 *  - No division on the path of consecutive ticks. The Hermite basis is tabulated per
 *    tick of a sample interval (@P@_DECIMATION phases x 4 unsigned 16-bit weights, in
 *    RAM: 8 bytes a phase); each value is at most three 16 x 16-bit products and one
 *    rounding by a 16-bit shift (inline products on AVR). Sample intervals may have any
 *    length: the phase indexes the weights, nothing divides by it.
 *  - One cursor, shared by every joint, caches the position in the program (run,
 *    repetition, sample, phase, the phase's weights and every joint's samples at both
 *    ends of the interval). The first call at a new tick moves it and evaluates every
 *    joint; the other joints at that tick are a copy. The next tick is one step (the
 *    samples are read from flash once per interval; at phase 0, where a run or a
 *    repetition changes, the values are the samples and no product is made). It starts
 *    at tick 0 with tick 0 evaluated, so the first tick costs no search.
 *  - Any other tick (a jump, backwards or forwards) re-seeks the cursor from the
 *    run start ticks (one scan of the runs and a few divisions): it costs more,
 *    never changes a value. Every value is a function of (joint, tick) alone.
 *  - The cursor is one static object: call @p@_eval (and @p@_goto) from one context
 *    only (the control loop), not from an interrupt and the main loop at once.
 * Returns 0 during the routine, 1 at or after its end (the rest pose, held), -1 on
 * an error: a bad joint or a negative tick. On an error the safe hold is written:
 * q = the joint's rest pose (@P@_REST_Q_<JOINT>; 0 for an unknown joint), qd = 0,
 * qdd = 0 (no motion). With a null pointer nothing is written and -1 returned.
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
