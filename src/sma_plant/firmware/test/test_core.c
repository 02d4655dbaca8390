/* Host unit tests of the firmware's portable core (core/): CRC-8, number formatting and
 * parsing, the line assembler, host frame decoding, the heartbeat state machine, command
 * handling and replies, samples, calibration and the duty mapping.
 *
 *   test_core            run every test; exit status 1 when one fails
 *   test_core crc        each stdin line -> its CRC-8 as two hex digits
 *   test_core fmt N      each stdin line (a float, strtof) -> fmt_real(v, N)
 *   test_core short      each stdin line (a float) -> fmt_real_short(v)
 *   test_core parse      each stdin line -> "ok <float %a>" or "err" (parse_real)
 *   test_core decode     each stdin line (a host frame) -> "ok <type> <seq> ..." or
 *                        "err <code>"
 * (the filter modes are the cross-checks against sma_plant.serial_protocol, driven by
 * src/sma_plant/test/test_firmware_core.py) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "sma_board.h"
#include "sma_proto.h"

static int failures, checks;

#define CHECK(cond)                                                                     \
    do {                                                                                \
        checks++;                                                                       \
        if (!(cond)) {                                                                  \
            failures++;                                                                 \
            fprintf(stderr, "%s:%d: FAILED: %s\n", __FILE__, __LINE__, #cond);        \
        }                                                                               \
    } while (0)
#define CHECK_STR(got, want)                                                            \
    do {                                                                                \
        checks++;                                                                       \
        if (strcmp((got), (want)) != 0) {                                               \
            failures++;                                                                 \
            fprintf(stderr, "%s:%d: FAILED: '%s' != '%s'\n", __FILE__, __LINE__, (got), \
                    (want));                                                            \
        }                                                                               \
    } while (0)

int lock_depth;
void board_lock(void) { lock_depth++; }
void board_unlock(void) { lock_depth--; }

/* ---- captured output ---------------------------------------------------------------- */
static char out_lines[32][PROTO_MAX_LINE + 1];
static int n_out;
static void tx(const char *line, uint8_t len)
{
    if (n_out < 32) {
        memcpy(out_lines[n_out], line, len);
        out_lines[n_out][len] = 0;
        n_out++;
    }
}
static cal_t saved;
static int n_saved;
static void save(const cal_t *c)
{
    saved = *c;
    n_saved++;
}

static const char *fmt(float v, int dec)
{
    static char buf[64];
    *fmt_real(buf, v, (uint8_t)dec) = 0;
    return buf;
}
static const char *fmt_s(float v)
{
    static char buf[64];
    *fmt_real_short(buf, v) = 0;
    return buf;
}

static void test_crc(void)
{
    CHECK(proto_crc8((const uint8_t *)"123456789", 9) == 0xF4);
    /* the examples of PROTOCOL.md 2 */
    CHECK(proto_crc8((const uint8_t *)"H,1", 3) == 0x12);
    CHECK(proto_crc8((const uint8_t *)"Q,1", 3) == 0x8A);
    CHECK(proto_crc8((const uint8_t *)"V,3,17,0.500000", 15) == 0x3E);
    CHECK(proto_crc8((const uint8_t *)"D,12,0.0412,2.5,0.8,01,7", 24) == 0xC8);
    const char *e = "E,4,RANGE,volts 1.5 outside 0..1";
    CHECK(proto_crc8((const uint8_t *)e, (uint8_t)strlen(e)) == 0xCD);
    char buf[PROTO_MAX_LINE] = "$H,1";
    uint8_t n = proto_finish(buf, 3);
    buf[n] = 0;
    CHECK_STR(buf, "$H,1*12\n");
}

static void test_format(void)
{
    CHECK_STR(fmt(0.0412f, 6), "0.041200");
    CHECK_STR(fmt(0.8f, 6), "0.800000");
    CHECK_STR(fmt(0.0f, 6), "0.000000");
    CHECK_STR(fmt(-0.0000001f, 6), "0.000000");  /* no "-0" */
    CHECK_STR(fmt(-1.5f, 4), "-1.5000");
    CHECK_STR(fmt(2.5f, 0), "3");                  /* half away from zero */
    CHECK_STR(fmt(0.00005f, 4), "0.0001");
    CHECK_STR(fmt(123456.0f, 2), "123456.00");
    CHECK_STR(fmt(NAN, 6), "nan");
    CHECK_STR(fmt(INFINITY, 6), "inf");
    CHECK_STR(fmt(-INFINITY, 6), "-inf");
    CHECK_STR(fmt(1e6f, 6), "1000000.000");       /* fewer decimals beyond uint32 */
    CHECK(strchr(fmt(3e20f, 6), 'e') != NULL);     /* d.dddddde20 */
    CHECK(fabsf(strtof(fmt(3e20f, 6), NULL) - 3e20f) < 1e15f);
    CHECK_STR(fmt_s(1.5f), "1.5");
    CHECK_STR(fmt_s(1.0f), "1");
    CHECK_STR(fmt_s(0.0412f), "0.0412");
    CHECK_STR(fmt_s(NAN), "nan");
    char b[16];
    *fmt_u32(b, 4294967295u) = 0;
    CHECK_STR(b, "4294967295");
    *fmt_u32(b, 0) = 0;
    CHECK_STR(b, "0");
    *fmt_hex8(b, 0x0A) = 0;
    CHECK_STR(b, "0A");
    /* every value the sample lines carry, 0 .. 1 in steps of 1e-6, round-trips exactly
     * through 6 decimals (the float nearest the printed decimal is the value) */
    int bad = 0;
    for (uint32_t i = 0; i <= 1000000u; i++) {
        float v = (float)i / 1e6f;
        if (strtof(fmt(v, 6), NULL) != v)
            bad++;
    }
    CHECK(bad == 0);
}

static int preal(const char *s, float *v) { return parse_real(s, (uint8_t)strlen(s), v); }

static void test_parse(void)
{
    float v;
    uint32_t u;
    uint8_t none;
    CHECK(preal("0.800000", &v) == 0 && v == 0.8f);
    CHECK(preal("4.12e-2", &v) == 0 && v == 0.0412f);
    CHECK(preal("-1.5", &v) == 0 && v == -1.5f);
    CHECK(preal("+.5", &v) == 0 && v == 0.5f);
    CHECK(preal("1.", &v) == 0 && v == 1.0f);
    CHECK(preal("1E3", &v) == 0 && v == 1000.0f);
    CHECK(preal("nan", &v) == 0 && isnan(v));
    CHECK(preal("-INF", &v) == 0 && isinf(v) && v < 0);
    CHECK(preal("1e40", &v) == 0 && isinf(v));
    CHECK(preal("1e-50", &v) == 0 && v == 0.0f);
    CHECK(preal("0.000000000000000000000000000000000001", &v) == 0 && v > 0.0f);
    const char *bad[] = {"", ".", "-", "1e", "1e1234", "1.2.3", "0x10", "1,0", " 1",
                         "1 ", "e5", "nana", "infinity", "1e+", "--1"};
    for (unsigned i = 0; i < sizeof(bad) / sizeof(bad[0]); i++)
        CHECK(preal(bad[i], &v) == -1);
    /* every 6-decimal command 0 .. 1.5 V parses to the float strtof gives */
    int mismatch = 0;
    char s[32];
    for (uint32_t i = 0; i <= 1500000u; i++) {
        snprintf(s, sizeof s, "%u.%06u", i / 1000000u, i % 1000000u);
        if (preal(s, &v) != 0 || v != strtof(s, NULL))
            mismatch++;
    }
    CHECK(mismatch == 0);
    CHECK(parse_u32("4294967295", 10, &u) == 0 && u == 4294967295u);
    CHECK(parse_u32("4294967296", 10, &u) == -1);
    CHECK(parse_u32("12345678901", 11, &u) == -1);
    CHECK(parse_u32("", 0, &u) == -1);
    CHECK(parse_u32("1a", 2, &u) == -1);
    CHECK(parse_int("-1", 2, &u, &none) == 0 && none == 1);
    CHECK(parse_int("-2", 2, &u, &none) == -1);
    CHECK(parse_int("17", 2, &u, &none) == 0 && none == 0 && u == 17);
    CHECK(is_word("hb_ms", 5) && !is_word("hb ms", 5) && !is_word("", 0));
}

static uint8_t feed(line_rx_t *rx, const char *s, uint8_t *last)
{
    uint8_t n = 0;
    for (; *s; s++) {
        uint8_t ev = line_rx_byte(rx, (uint8_t)*s);
        if (ev != LINE_NONE) {
            *last = ev;
            n++;
        }
    }
    return n;
}

static void test_line_rx(void)
{
    line_rx_t rx;
    uint8_t ev = 0;
    line_rx_init(&rx);
    CHECK(feed(&rx, "\n\r\n", &ev) == 0); /* empty lines are ignored */
    CHECK(feed(&rx, "$H,1*12\r\n", &ev) == 1 && ev == LINE_READY && rx.len == 7 &&
          !rx.garbage);
    CHECK(feed(&rx, "noise$H,1*12\n", &ev) == 1 && ev == LINE_READY && rx.garbage &&
          rx.len == 7 && rx.buf[0] == '$');
    CHECK(feed(&rx, "$V,1,2,0.5$H,1*12\n", &ev) == 1 && ev == LINE_READY && rx.garbage);
    CHECK(feed(&rx, "no dollar\n", &ev) == 1 && ev == LINE_NO_DOLLAR);
    char longl[400];
    memset(longl, 'x', 300);
    longl[0] = '$';
    strcpy(longl + 300, "\n$H,1*12\n");
    int n_ov = 0, n_ready = 0;
    for (char *p = longl; *p; p++) {
        uint8_t e = line_rx_byte(&rx, (uint8_t)*p);
        n_ov += e == LINE_OVERFLOW;
        n_ready += e == LINE_READY;
    }
    CHECK(n_ov == 1 && n_ready == 1); /* one overflow, then resynchronised */
    /* 159 bytes + '\n' = 160: the longest line; 160 + '\n' overflows */
    memset(longl, 'x', 200);
    longl[0] = '$';
    longl[159] = '\n';
    longl[160] = 0;
    n_ov = 0;
    for (char *p = longl; *p; p++)
        n_ov += line_rx_byte(&rx, (uint8_t)*p) == LINE_OVERFLOW;
    CHECK(n_ov == 0);
    memset(longl, 'x', 200);
    longl[0] = '$';
    longl[160] = '\n';
    longl[161] = 0;
    n_ov = 0;
    for (char *p = longl; *p; p++)
        n_ov += line_rx_byte(&rx, (uint8_t)*p) == LINE_OVERFLOW;
    CHECK(n_ov == 1);
}

static uint8_t dec(const char *s, host_frame_t *f)
{
    const char *why;
    return proto_decode_host(s, (uint8_t)strlen(s), f, &why);
}

static void test_decode(void)
{
    host_frame_t f;
    CHECK(dec("$V,3,17,0.500000*3E", &f) == ERR_NONE && f.type == 'V' && f.seq == 3 &&
          f.tick == 17 && !f.tick_none && f.volts == 0.5f);
    CHECK(dec("$H,1*12", &f) == ERR_NONE && f.type == 'H' && f.seq == 1);
    CHECK(dec("$Q,1*8A", &f) == ERR_NONE && f.type == 'Q');
    CHECK(dec("$V,3,17,0.500000*3F", &f) == ERR_CRC);
    CHECK(dec("$V,3,17,0.500000*3e", &f) == ERR_SYNTAX); /* lower-case checksum */
    CHECK(dec("$H,1", &f) == ERR_SYNTAX);
    CHECK(dec("H,1*12", &f) == ERR_SYNTAX);
    char line[PROTO_MAX_LINE];
    const char *payloads[] = {"X,1", "D,12,0.0412,2.5,0.8,01,7", "V,1,2", "V,1,2,abc",
                              "C,1,bad key,3", "H,1,2", "V,1,-2,0.5", "C,1,hb_ms,-1",
                              "V,1,-1,0.5"};
    uint8_t want[] = {ERR_UNKNOWN, ERR_UNKNOWN, ERR_SYNTAX, ERR_SYNTAX, ERR_SYNTAX,
                      ERR_SYNTAX, ERR_SYNTAX, ERR_NONE, ERR_NONE};
    for (unsigned i = 0; i < sizeof(want); i++) {
        line[0] = '$';
        strcpy(line + 1, payloads[i]);
        uint8_t n = proto_finish(line, (uint8_t)strlen(payloads[i]));
        CHECK(dec((line[n - 1] = 0, line), &f) == want[i]);
    }
}

/* ---- the board ------------------------------------------------------------------------ */

static board_t B;
static line_rx_t RX;
static volatile uint32_t NOW;
static uint16_t OCR;
static tick_snap_t SNAP;
static char DLINE[PROTO_MAX_LINE + 1];

/* ADC of one tick: constant readings on the three channels */
static adc_tick_t adc_const(uint16_t a0, uint16_t a1, uint16_t a2)
{
    adc_tick_t a;
    adc_tick_clear(&a);
    for (int i = 0; i < 16; i++) {
        adc_tick_add(&a, 0, a0);
        adc_tick_add(&a, 1, a1);
        adc_tick_add(&a, 2, a2);
    }
    return a;
}
static adc_tick_t ADC_NOW;

/* run the 1 kHz interrupt for `ms` ms (samples formatted as the main loop would) */
static void run_ms(int ms)
{
    for (int i = 0; i < ms; i++) {
        NOW++;
        if (board_ms(&B, NOW))
            OCR = 0;
        if (NOW % MS_PER_TICK == 0) {
            OCR = board_boundary(&B, &ADC_NOW, &SNAP);
            uint8_t n = board_sample(&B, &SNAP, DLINE);
            DLINE[n] = 0;
            if (n)
                tx(DLINE, n);
        }
    }
}

static void host(const char *payload)
{
    char line[PROTO_MAX_LINE + 1];
    line[0] = '$';
    strcpy(line + 1, payload);
    uint8_t n = proto_finish(line, (uint8_t)strlen(payload));
    for (uint8_t i = 0; i < n; i++) {
        uint8_t ev = line_rx_byte(&RX, (uint8_t)line[i]);
        if (ev != LINE_NONE)
            board_handle_rx(&B, &RX, ev, NOW, tx, save);
    }
}
static void host_raw(const char *s)
{
    for (; *s; s++) {
        uint8_t ev = line_rx_byte(&RX, (uint8_t)*s);
        if (ev != LINE_NONE)
            board_handle_rx(&B, &RX, ev, NOW, tx, save);
    }
}

static int count_prefix(const char *prefix)
{
    int n = 0;
    for (int i = 0; i < n_out; i++)
        n += strncmp(out_lines[i], prefix, strlen(prefix)) == 0;
    return n;
}
static const char *last_prefix(const char *prefix)
{
    for (int i = n_out - 1; i >= 0; i--)
        if (strncmp(out_lines[i], prefix, strlen(prefix)) == 0)
            return out_lines[i];
    return "";
}
/* field k (0 = type) of a line "$T,a,b*CC\n" */
static const char *field(const char *line, int k)
{
    static char f[PROTO_MAX_LINE];
    const char *p = line + 1;
    for (int i = 0; i < k; i++) {
        p = strchr(p, ',');
        if (!p)
            return "";
        p++;
    }
    size_t n = strcspn(p, ",*");
    memcpy(f, p, n);
    f[n] = 0;
    return f;
}
static unsigned flags_of(const char *dline) { return (unsigned)strtoul(field(dline, 5), 0, 16); }

static void reset_board(void)
{
    board_init(&B, NULL);
    line_rx_init(&RX);
    NOW = 0;
    OCR = 0;
    n_out = 0;
    /* 2.0 V supply (ADC2 = 1.0 V: 204.8 LSB), sensor at mid-range, 1 A on the shunt */
    ADC_NOW = adc_const(512, 0, 205);
}

static void test_heartbeat(void)
{
    reset_board();
    run_ms(10);
    /* from power-up: fallback, RESET, no command */
    CHECK(OCR == 0);
    CHECK(flags_of(last_prefix("$D")) == (FLAG_WATCHDOG | FLAG_RESET));
    CHECK_STR(field(last_prefix("$D"), 6), "-1");
    host("V,1,-1,0.500000");
    CHECK(OCR == 0); /* applied at the next boundary, not before */
    run_ms(5);
    CHECK(OCR > 0);
    run_ms(5);
    const char *d = last_prefix("$D");
    CHECK(flags_of(d) == 0); /* RESET cleared by the first valid frame, armed */
    CHECK_STR(field(d, 4), "0.500000");
    CHECK_STR(field(d, 6), "1");
    /* duty = (V / Vs)^2 of TOP + 1 counts; the measured supply is (205 + 0.5) LSB * 2 */
    float vs = (205.0f + 0.5f) * 5.0f / 1024.0f * 2.0f;
    CHECK(OCR == (uint16_t)(0.25f / (vs * vs) * 8000.0f + 0.5f));
    /* the host goes silent: 0 V hb_ms - 1 ms (counts) after the last valid V, mid-tick:
     * within hb_ms of it whatever its instant within the ms */
    uint32_t t_last = NOW;
    host("V,2,-1,0.500000");
    int cut_at = -1;
    for (int i = 1; i <= 60; i++) {
        run_ms(1);
        if (OCR == 0 && cut_at < 0)
            cut_at = (int)(NOW - t_last);
    }
    CHECK(cut_at == 49);
    CHECK(B.trips == 1); /* the fallback from power-up is no trip */
    CHECK(flags_of(last_prefix("$D")) & FLAG_WATCHDOG);
    CHECK_STR(field(last_prefix("$D"), 4), "0.000000");
    /* H, Q and C are no heartbeats */
    host("H,3");
    host("Q,4");
    run_ms(10);
    CHECK(OCR == 0);
    /* a refused V is no heartbeat */
    host("V,5,-1,1.500000");
    run_ms(10);
    CHECK(OCR == 0);
    CHECK_STR(last_prefix("$E"), "$E,5,RANGE,volts 1.5 outside 0..1*00\n");
    /* the next valid V re-arms at the next boundary */
    host("V,6,-1,0.300000");
    run_ms(5);
    CHECK(OCR > 0);
    /* configured timeout */
    host("C,7,hb_ms,20");
    CHECK(strncmp(last_prefix("$A"), "$A,7,hb_ms,20*", 14) == 0);
    host("V,8,-1,0.300000");
    t_last = NOW;
    cut_at = -1;
    for (int i = 0; i < 40; i++) {
        run_ms(1);
        if (OCR == 0 && cut_at < 0)
            cut_at = (int)(NOW - t_last);
    }
    CHECK(cut_at == 19);
    CHECK(lock_depth == 0);
}

static void test_held_voltage_when_cut(void)
{
    reset_board();
    host("V,1,-1,0.800000");
    run_ms(5);
    /* V at ms 7, hb 50: cut at count 56, 1 ms into the tick [55, 60) */
    NOW = 7;
    host("V,2,-1,0.800000");
    while (NOW < 60)
        run_ms(1);
    const char *d = last_prefix("$D");
    /* 1 of 5 ms on: rms 0.8 * sqrt(1/5) */
    CHECK(fabsf(strtof(field(d, 4), 0) - 0.8f * sqrtf(0.2f)) < 1e-6f);
    CHECK(flags_of(d) & FLAG_WATCHDOG);
}

static void test_replies_and_errors(void)
{
    reset_board();
    host("H,9");
    CHECK(strncmp(last_prefix("$K"), "$K,9,0*", 7) == 0);
    run_ms(15);
    host("Q,10");
    const char *i = last_prefix("$I");
    CHECK_STR(field(i, 1), "10");
    CHECK_STR(field(i, 2), "1");
    CHECK_STR(field(i, 3), BOARD_ID);
    CHECK_STR(field(i, 5), "5000");
    CHECK_STR(field(i, 6), "1");
    CHECK_STR(field(i, 7), "50");
    n_out = 0;
    host_raw("$V,3,17,0.500000*3F\n"); /* bad CRC */
    CHECK(strncmp(last_prefix("$E"), "$E,-1,CRC,", 10) == 0);
    host_raw("garbage\n");
    CHECK(strncmp(last_prefix("$E"), "$E,-1,SYNTAX,", 13) == 0);
    host("X,1");
    CHECK(strncmp(last_prefix("$E"), "$E,-1,UNKNOWN,", 14) == 0);
    host("V,11,-1,nan");
    CHECK(strncmp(last_prefix("$E"), "$E,11,RANGE,volts nan", 21) == 0);
    host("V,12,-1,inf");
    CHECK(strncmp(last_prefix("$E"), "$E,12,RANGE,", 12) == 0);
    host("V,13,-1,-0.1");
    CHECK(strncmp(last_prefix("$E"), "$E,13,RANGE,", 12) == 0);
    host("C,14,nope,1");
    CHECK(strncmp(last_prefix("$E"), "$E,14,UNKNOWN,config key nope", 29) == 0);
    host("C,15,hb_ms,5");
    CHECK(strncmp(last_prefix("$E"), "$E,15,RANGE,", 12) == 0);
    char longl[200];
    memset(longl, 'x', 190);
    longl[0] = '$';
    strcpy(longl + 190, "\n");
    host_raw(longl);
    CHECK(strncmp(last_prefix("$E"), "$E,-1,OVERFLOW,", 15) == 0);
    /* reset mid-line: the tail of a cut frame, then a whole frame: both handled */
    host_raw("$V,16,-1,0.5");
    host("V,17,-1,0.400000");
    CHECK(strncmp(last_prefix("$E"), "$E,-1,SYNTAX,garbage", 20) == 0);
    CHECK(B.v_cmd == 0.4f && B.seq_cmd == 17);
    /* every error line is a valid frame, and the next sample carries RX_ERROR once */
    for (int k = 0; k < n_out; k++) {
        const char *l = out_lines[k];
        const char *star = strrchr(l, '*');
        CHECK(star && proto_crc8((const uint8_t *)l + 1, (uint8_t)(star - l - 1)) ==
                          (uint8_t)strtoul(star + 1, 0, 16));
    }
    run_ms(5);
    CHECK(flags_of(last_prefix("$D")) & FLAG_RX_ERROR);
    run_ms(5);
    CHECK(!(flags_of(last_prefix("$D")) & FLAG_RX_ERROR));
    /* stream off: no samples */
    host("C,18,stream,0");
    int before = count_prefix("$D");
    run_ms(20);
    CHECK(count_prefix("$D") == before);
    host("C,19,stream,1");
    run_ms(5);
    CHECK(count_prefix("$D") == before + 1);
}

static void test_samples_and_calibration(void)
{
    reset_board();
    /* default calibration: 0.5 V (1638/16 LSB) at 0, 4.5 V (14746/16) at 0.08 */
    cal_t c;
    cal_default(&c);
    CHECK(fabsf(cal_strain(&c, 1638.0f)) < 1e-9f);
    CHECK(fabsf(cal_strain(&c, 14746.0f) - 0.08f) < 1e-7f);
    CHECK(fabsf(cal_strain(&c, (1638.0f + 14746.0f) / 2) - 0.04f) < 1e-7f);
    /* the sensor on a rail: nan and SENSOR_FAULT */
    ADC_NOW = adc_const(0, 0, 205);
    run_ms(5);
    const char *d = last_prefix("$D");
    CHECK_STR(field(d, 2), "nan");
    CHECK(flags_of(d) & FLAG_SENSOR_FAULT);
    ADC_NOW = adc_const(1023, 0, 205);
    run_ms(5);
    CHECK_STR(field(last_prefix("$D"), 2), "nan");
    /* one reading at the rail within the tick is enough */
    ADC_NOW = adc_const(512, 0, 205);
    adc_tick_add(&ADC_NOW, 0, 2);
    run_ms(5);
    CHECK_STR(field(last_prefix("$D"), 2), "nan");
    /* capture calibration: the sensor at 300 LSB is strain 0.01, at 700 LSB 0.05 */
    ADC_NOW = adc_const(300, 0, 205);
    host("C,1,cal0,0");      /* no valid reading yet (the last tick was a fault) */
    CHECK(strncmp(last_prefix("$E"), "$E,1,RANGE,", 11) == 0);
    run_ms(5);
    host("C,2,cal0,10000");
    CHECK(strncmp(last_prefix("$A"), "$A,2,cal0,10000*", 16) == 0);
    ADC_NOW = adc_const(700, 0, 205);
    run_ms(5);
    host("C,3,cal1,50000");
    CHECK(n_saved == 2 && saved.adc[0] == 4800 && saved.adc[1] == 11200 &&
          saved.ppm[0] == 10000 && saved.ppm[1] == 50000);
    ADC_NOW = adc_const(500, 0, 205);
    run_ms(5);
    CHECK_STR(field(last_prefix("$D"), 2), "0.030000");
    /* direct points */
    host("C,4,cal1_adc,4801"); /* closer than 1 LSB to point 0: refused */
    CHECK(strncmp(last_prefix("$E"), "$E,4,RANGE,", 11) == 0);
    host("C,5,cal1_adc,8000");
    CHECK(strncmp(last_prefix("$A"), "$A,5,cal1_adc,8000*", 19) == 0);
    CHECK(n_saved == 3 && saved.adc[1] == 8000);
    /* stored calibration is used at start-up; a bad one is replaced by the default */
    board_init(&B, &saved);
    CHECK(B.cal.adc[1] == 8000);
    cal_t broken = saved;
    broken.adc[1] = broken.adc[0];
    board_init(&B, &broken);
    CHECK(B.cal.adc[0] == CAL_DEFAULT_A0);
    /* current: the RC-filtered mean of the PWM current is duty * I_on; the board reports
     * the rms current V / R. Supply 2 V, wire 0.4 ohm, 0.8 V: duty 0.16, I_on 5 A,
     * mean 0.8 A (shunt 1 V/A: 163.84 LSB), rms 2 A */
    reset_board();
    ADC_NOW = adc_const(512, 164, 205);
    run_ms(5); /* a first supply reading */
    host("V,1,-1,0.800000");
    run_ms(10);
    d = last_prefix("$D");
    float vs = (205.0f + 0.5f) * 5.0f / 1024.0f * 2.0f;
    float want = 164.0f * 5.0f / 1024.0f * vs / 0.8f;
    CHECK(fabsf(strtof(field(d, 3), 0) - want) < 1e-4f);
    if (fabsf(strtof(field(d, 3), 0) - want) >= 1e-4f)
        fprintf(stderr, "current: %s, want %f (%s)\n", field(d, 3), want, d);
    /* over the limit: OVERCURRENT, the output held off */
    ADC_NOW = adc_const(512, 700, 205);
    run_ms(5);
    CHECK(flags_of(last_prefix("$D")) & FLAG_OVERCURRENT);
    run_ms(5);
    CHECK(OCR == 0);
}

static void test_duty(void)
{
    CHECK(duty_counts(0.5f, 2.0f, 7999) == 500);  /* (0.5 / 2)^2 * 8000 */
    CHECK(duty_counts(1.0f, 2.0f, 7999) == 2000);
    CHECK(duty_counts(0.0f, 2.0f, 7999) == 0);
    CHECK(duty_counts(NAN, 2.0f, 7999) == 0);
    CHECK(duty_counts(0.5f, 0.0f, 7999) == 0);     /* no supply */
    CHECK(duty_counts(2.5f, 2.0f, 7999) == 8000);  /* saturated: always on */
    CHECK(duty_counts(0.001f, 2.0f, 7999) == 1);   /* a nonzero command is never off */
}

/* ---- filter modes (cross-checks with the Python implementation) ------------------------ */
static int filter(const char *mode, const char *arg)
{
    char line[512];
    while (fgets(line, sizeof line, stdin)) {
        size_t n = strcspn(line, "\n");
        line[n] = 0;
        char out[600];
        if (!strcmp(mode, "crc")) {
            printf("%02X\n", proto_crc8((const uint8_t *)line, (uint8_t)n));
        } else if (!strcmp(mode, "fmt") || !strcmp(mode, "short")) {
            float v = strtof(line, NULL);
            char *e = !strcmp(mode, "fmt") ? fmt_real(out, v, (uint8_t)atoi(arg))
                                           : fmt_real_short(out, v);
            *e = 0;
            printf("%s\n", out);
        } else if (!strcmp(mode, "parse")) {
            float v;
            if (n < 256 && parse_real(line, (uint8_t)n, &v) == 0)
                printf("ok %a\n", (double)v);
            else
                printf("err\n");
        } else if (!strcmp(mode, "decode")) {
            host_frame_t f;
            const char *why;
            uint8_t err = n < 256 ? proto_decode_host(line, (uint8_t)n, &f, &why)
                                  : ERR_OVERFLOW;
            if (err)
                printf("err %s\n", proto_err_code[err]);
            else if (f.type == 'V')
                printf("ok V %u %s %a\n", (unsigned)f.seq,
                       f.tick_none ? "-1" : (sprintf(out, "%u", (unsigned)f.tick), out),
                       (double)f.volts);
            else if (f.type == 'C')
                printf("ok C %u %s %s\n", (unsigned)f.seq, f.key,
                       f.value_none ? "-1" : (sprintf(out, "%u", (unsigned)f.value), out));
            else
                printf("ok %c %u\n", f.type, (unsigned)f.seq);
        } else {
            fprintf(stderr, "unknown mode %s\n", mode);
            return 2;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1)
        return filter(argv[1], argc > 2 ? argv[2] : "6");
    test_crc();
    test_format();
    test_parse();
    test_line_rx();
    test_decode();
    test_duty();
    test_heartbeat();
    test_held_voltage_when_cut();
    test_replies_and_errors();
    test_samples_and_calibration();
    printf("test_core: %d checks, %d failed\n", checks, failures);
    return failures ? 1 : 0;
}
