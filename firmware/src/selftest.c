/*
 * selftest.c - the line protocol of selftest.h (test scaffolding, not part of the unit).
 */
#include "selftest.h"

#include <stdint.h>

#include "app.h"
#include "io.h"
#include "fixed.h"
#include "loop.h"

static loop_q31_t S;
static app_t app;
static gainset_t slots[2];
static volatile int32_t bench_sink;
static int last_char;            /* the byte that ended the last number */

__attribute__((noinline, noipa)) void bench_begin(void)      /* noipa: -flto must not fold the two markers into one */
{
    __asm__ volatile("" ::: "memory");
}

__attribute__((noinline, noipa)) void bench_end(void)
{
    __asm__ volatile("" ::: "memory");
}

static void put_str(const char *s)
{
    while (*s) {
        io_putc(*s++);
    }
}

static void put_int(int64_t v)
{
    char buf[24];
    int i = 0;
    uint64_t m = v < 0 ? (uint64_t)(-(v + 1)) + 1u : (uint64_t)v;

    if (v < 0) {
        io_putc('-');
    }
    do {
        buf[i++] = (char)('0' + (int)(m % 10u));
        m /= 10u;
    } while (m);
    while (i) {
        io_putc(buf[--i]);
    }
}

/* Next integer of the line into *v; 0 at the end of the line (or input), -1 on junk. */
static int get_int(int64_t *v)
{
    int c = last_char, neg = 0, digits = 0;
    uint64_t m = 0;

    while (c == ' ') {
        c = io_getc();
    }
    if (c == '\n' || c == '\r' || c < 0) {
        last_char = c;
        return 0;
    }
    if (c == '-') {
        neg = 1;
        c = io_getc();
    }
    while (c >= '0' && c <= '9') {
        m = m * 10u + (uint64_t)(c - '0');
        digits++;
        c = io_getc();
    }
    last_char = c;
    if (!digits || m > (uint64_t)INT64_MAX) {
        return -1;
    }
    *v = neg ? -(int64_t)m : (int64_t)m;
    return 1;
}

static int get_ints(int64_t *v, int count)
{
    int i;

    for (i = 0; i < count; i++) {
        if (get_int(&v[i]) != 1) {
            return -1;
        }
    }
    return 0;
}

static void get_array(int32_t *dst, int count, int *bad)
{
    int64_t v;
    int i;

    for (i = 0; i < count; i++) {
        if (get_int(&v) != 1) {
            *bad = 1;
            return;
        }
        dst[i] = (int32_t)v;
    }
}

static int get_gainset(void)
{
    int64_t h[18];
    gainset_t *g;
    int n, bad = 0;

    if (get_ints(h, 18) || h[0] < 0 || h[0] > 1 || h[2] < 1 || h[2] > N_MAX) {
        return -1;
    }
    g = &slots[h[0]];
    n = (int)h[2];
    g->node = (uint8_t)h[1];
    g->n = (uint8_t)n;
    g->sA = (uint8_t)h[3];
    g->sB = (uint8_t)h[4];
    g->sC = (uint8_t)h[5];
    g->sF = (uint8_t)h[6];
    g->sK = (uint8_t)h[7];
    g->sX = (uint8_t)h[8];
    g->sU = (uint8_t)h[9];
    g->adc_bits = (uint8_t)h[10];
    g->dac_bits = (uint8_t)h[11];
    g->adc_zero = (int32_t)h[12];
    g->dac_zero = (int32_t)h[13];
    g->u_min = (int32_t)h[14];
    g->u_max = (int32_t)h[15];
    g->u_safe = (int32_t)h[16];
    g->version = (uint64_t)h[17];
    get_array(g->q + 4 * n + 1, n * n, &bad);        /* A, after B, C, F, K (gainset.h) */
    get_array(g->q, 4 * n + 1, &bad);                /* B, C, F, K */
    return bad ? -1 : 0;
}

static void put_state(void)
{
    int i;

    put_int(S.u_q);
    io_putc(' ');
    put_int(S.dac_prev);
    io_putc(' ');
    put_int(S.y0_q);
    for (i = 0; S.gs && i < S.gs->n; i++) {
        io_putc(' ');
        put_int(S.xhat[i]);
    }
}

static void run_steps(void)
{
    int64_t v;
    int first = 1;

    while (get_int(&v) == 1) {
        if (!first) {
            io_putc(' ');
        }
        put_int(loop_step(&S, (int32_t)v));
        first = 0;
    }
}

/* the driver functions stay out of line: tools/icount.py leaves their instructions out by name */
__attribute__((noinline)) static void run_bench(int64_t count, int64_t adc)
{
    int64_t i;

    bench_begin();
    for (i = 0; i < count; i++) {
        bench_sink = loop_step(&S, (int32_t)(adc + (i & 7)));
    }
    bench_end();
    put_int(bench_sink);
}

#define BENCH_FRAMES 32     /* the most A samples: one prebuilt frame each, sample numbers moving forward */

/* count ADC frames (samples 1..count, counters in turn) through app_on_frame: the whole per-sample work */
__attribute__((noinline)) static int run_frames(int64_t count, int64_t adc)
{
    static can_frame_t in[BENCH_FRAMES + 1];
    can_frame_t out[APP_OUT_MAX];
    frame_t f = {0};
    int64_t i;
    int sent = 0;

    if (count < 0 || count > BENCH_FRAMES) {
        return -1;
    }
    (void)app_init(&app, slots[0].node, &slots[0], fx_align(S.y0_q, slots[0].sX, 16), 3);
    f.kind = FRAME_ADC;
    f.node = slots[0].node;
    for (i = 0; i <= count; i++) {
        f.value = (uint16_t)(adc + (i & 7));
        f.sample = (uint16_t)i;
        f.counter = (uint8_t)(i & 15);
        (void)frames_encode_pdo(&f, &in[i]);
    }
    sent = app_on_frame(&app, &in[0], out);       /* the first sample (no history yet) outside */
    bench_begin();
    for (i = 1; i <= count; i++) {
        sent += app_on_frame(&app, &in[i], out);
    }
    bench_end();
    put_int(sent);
    return 0;
}

/* One command whose letter is cmd; returns 0, or 1 to stop (status in *status). */
__attribute__((noinline)) static int command(int cmd, int *status)
{
    int64_t a[2];

    switch (cmd) {
    case 'G': if (get_gainset()) { return -1; } put_str("ok"); break;
    case 'I': if (get_ints(a, 2) || a[0] < 0 || a[0] > 1) { return -1; }
              put_int(loop_init(&S, &slots[a[0]], (int)a[1])); break;
    case 'W': if (get_ints(a, 1) || a[0] < 0 || a[0] > 1) { return -1; }
              put_int(loop_switch(&S, &slots[a[0]])); break;
    case 'P': if (get_ints(a, 1)) { return -1; } loop_set_setpoint(&S, a[0]); put_str("ok"); break;
    case 'Y': run_steps(); break;
    case 'H': if (get_ints(a, 1)) { return -1; } loop_hold(&S, (int32_t)a[0]); put_str("ok"); break;
    case 'R': if (get_ints(a, 1)) { return -1; } loop_reset(&S, (int32_t)a[0]); put_str("ok"); break;
    case 'O': loop_coast(&S); put_str("ok"); break;
    case 'S': put_state(); break;
    case 'B': if (get_ints(a, 2)) { return -1; } run_bench(a[0], a[1]); break;
    case 'A': if (get_ints(a, 2) || run_frames(a[0], a[1])) { return -1; } break;
    case 'M': put_int(io_stack_used()); break;
    case 'X': if (get_ints(a, 1)) { return -1; } *status = (int)a[0]; return 1;
    default: return -1;
    }
    return 0;
}

__attribute__((noinline)) int selftest_run(void)
{
    int status = 0;

    put_str("ready\n");
    for (;;) {
        int c = io_getc(), rc;

        if (c < 0) {
            return status;
        }
        if (c == '\n' || c == '\r' || c == ' ') {
            continue;
        }
        last_char = io_getc();
        rc = command(c, &status);
        if (rc > 0) {
            return status;
        }
        if (rc < 0) {
            put_str("err");
        }
        while (last_char != '\n' && last_char >= 0) {      /* skip the rest of the line */
            last_char = io_getc();
        }
        io_putc('\n');
        if (last_char < 0) {
            return status;
        }
    }
}
