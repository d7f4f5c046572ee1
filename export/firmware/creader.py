"""C template of the reader of ``trajectory.bin`` (``@p@``: the C prefix, ``@P@``: in capitals).

It mirrors :func:`elltio.export.firmware.binfmt.from_bytes`: the same checks in the same
order (length, magic, version, announced size, CRC-32, header, program).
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
