/* The board's behaviour (see sma_board.h). Portable C99, no AVR headers. */
#include "sma_board.h"

#include <math.h>
#include <string.h>

void cal_default(cal_t *c)
{
    c->adc[0] = CAL_DEFAULT_A0;
    c->ppm[0] = CAL_DEFAULT_P0;
    c->adc[1] = CAL_DEFAULT_A1;
    c->ppm[1] = CAL_DEFAULT_P1;
}

uint8_t cal_ok(const cal_t *c)
{
    for (uint8_t i = 0; i < 2; i++)
        if (c->adc[i] > CAL_ADC_MAX || c->ppm[i] > CAL_PPM_MAX)
            return 0;
    int32_t d = (int32_t)c->adc[1] - (int32_t)c->adc[0];
    return d >= 16 || d <= -16; /* at least one LSB apart */
}

float cal_strain(const cal_t *c, float adc16)
{
    float a0 = (float)c->adc[0], p0 = (float)c->ppm[0];
    float slope = ((float)c->ppm[1] - p0) / ((float)c->adc[1] - a0); /* ppm per 1/16 LSB */
    return (p0 + (adc16 - a0) * slope) * 1e-6f;
}

void adc_tick_clear(adc_tick_t *a)
{
    memset(a, 0, sizeof(*a));
    a->min0 = 0xFFFFu;
}

void adc_tick_add(adc_tick_t *a, uint8_t ch, uint16_t value)
{
    if (ch > 2)
        return;
    a->sum[ch] += value;
    a->n[ch]++;
    if (ch == 0) {
        if (value < a->min0)
            a->min0 = value;
        if (value > a->max0)
            a->max0 = value;
    }
}

uint16_t duty_counts(float volts, float vs, uint16_t top)
{
    if (!(volts > 0.0f) || !(vs > 0.0f))
        return 0;
    float r = volts / vs;
    float d = r * r;
    if (d >= 1.0f)
        return (uint16_t)(top + 1u);
    float c = d * (float)(top + 1u) + 0.5f;
    if (c < 1.0f)
        return 1; /* the shortest pulse rather than nothing for a nonzero command */
    return (uint16_t)c;
}

void board_init(board_t *b, const cal_t *stored)
{
    memset(b, 0, sizeof(*b));
    b->v_max = V_MAX;
    b->hb_ms = HB_MS_DEFAULT;
    b->stream = 1;
    if (stored && cal_ok(stored))
        b->cal = *stored;
    else
        cal_default(&b->cal);
    b->fallback = 1; /* 0 V from power-up until the first valid V */
    b->wd_in_tick = 1;
    b->reset_flag = 1;
    b->adc0_16 = -1.0f;
}

/* The heartbeat: no valid V for hb_ms. The ms counter has 1 ms steps and last_v_ms is
 * the count when the V's '\n' arrived (up to 1 ms after the true instant), so the output
 * is switched off when the count reaches last_v_ms + hb_ms - 1: between hb_ms - 2 and
 * hb_ms - 1 ms after the V arrived, i.e. always within hb_ms of it (PROTOCOL.md 3:
 * "MUST apply 0 V ... whenever no valid V has been received for T_hb"). The host re-sends
 * every 10 ms, so 1 ms early costs nothing. */
static uint8_t hb_expired(const board_t *b, uint32_t now_ms)
{
    return !b->have_cmd || (uint32_t)(now_ms - b->last_v_ms) + 1u >= b->hb_ms;
}

uint8_t board_ms(board_t *b, uint32_t now_ms)
{
    b->now_ms = now_ms;
    if (b->ocr_out)
        b->on_ms++; /* the ms that just ended had the output on */
    if (!hb_expired(b, now_ms))
        return 0;
    if (!b->fallback) {
        b->fallback = 1;
        b->trips++;
    }
    b->wd_in_tick = 1;
    if (b->ocr_out) {
        b->ocr_out = 0;
        b->v_out = 0.0f;
        return 1;
    }
    return 0;
}

uint16_t board_boundary(board_t *b, const adc_tick_t *adc, tick_snap_t *snap)
{
    /* the tick that just ended */
    snap->tick = ++b->tick;
    snap->v_start = b->v_tick_start;
    snap->on_ms = b->on_ms;
    snap->flags = (uint8_t)((b->wd_in_tick ? FLAG_WATCHDOG : 0) |
                            (b->oc_hold ? FLAG_OVERCURRENT : 0) |
                            (b->overrun ? FLAG_OVERRUN : 0));
    b->overrun = 0;
    snap->seq = b->seq_out;
    snap->seq_valid = b->seq_out_valid;
    snap->adc = *adc;
    /* the next tick: the newest valid V, unless the heartbeat or the current limit
     * holds the output off */
    if (b->oc_hold)
        b->oc_hold--;
    if (!hb_expired(b, b->now_ms))
        b->fallback = 0; /* a valid V within hb_ms re-arms the output */
    b->on_ms = 0;
    b->wd_in_tick = b->fallback;
    if (b->fallback || b->oc_hold || !b->have_cmd) {
        b->ocr_out = 0;
        b->v_out = 0.0f;
    } else {
        b->ocr_out = b->ocr_cmd;
        b->v_out = b->ocr_cmd ? b->v_eff_cmd : 0.0f;
        b->seq_out = b->seq_cmd;
        b->seq_out_valid = 1;
    }
    b->v_tick_start = b->v_out;
    return b->ocr_out;
}

/* ---- host frames ----------------------------------------------------------------- */

static char *put(char *dst, const char *s)
{
    while (*s)
        *dst++ = *s++;
    return dst;
}

/* the one buffer of the replies (the main loop's, one reply at a time): three of them
 * on the stack would not fit the ATmega328P's 2 KB with the rest */
static char buf[PROTO_MAX_LINE];

static void send_error(board_t *b, board_tx_fn tx, const uint32_t *seq, uint8_t code,
                       const char *text, const char *text2)
{
    char *p = buf;
    *p++ = '$';
    p = put(p, "E,");
    if (seq)
        p = fmt_u32(p, *seq);
    else
        p = put(p, "-1");
    *p++ = ',';
    p = put(p, proto_err_code[code]);
    *p++ = ',';
    uint8_t room = 64;  /* text: at most 64 characters */
    while (*text && room) {
        *p++ = *text++;
        room--;
    }
    while (text2 && *text2 && room) {
        *p++ = *text2++;
        room--;
    }
    tx(buf, proto_finish(buf, (uint8_t)(p - buf - 1)));
    b->rx_error = 1;
}

/* the compare value of the current command on the latest supply reading */
static void recompute_duty(board_t *b)
{
    uint16_t ocr = duty_counts(b->v_cmd, b->supply, PWM_TOP);
    float v_eff = b->v_cmd < b->supply ? b->v_cmd : b->supply;
    board_lock();
    b->ocr_cmd = ocr;
    b->v_eff_cmd = v_eff;
    board_unlock();
}

static void handle_config(board_t *b, const host_frame_t *f, board_tx_fn tx,
                          board_save_fn save)
{
    const char *k = f->key;
    uint32_t lo, hi;
    int8_t cal = -1;       /* calibration point 0/1 */
    uint8_t cal_adc = 0;   /* the raw reading rather than a capture */
    if (!strcmp(k, "hb_ms")) {
        lo = HB_MS_MIN;
        hi = HB_MS_MAX;
    } else if (!strcmp(k, "stream")) {
        lo = 0;
        hi = 1;
    } else if (!strcmp(k, "cal0") || !strcmp(k, "cal1")) {
        cal = (int8_t)(k[3] - '0');
        lo = 0;
        hi = CAL_PPM_MAX;
    } else if (!strcmp(k, "cal0_adc") || !strcmp(k, "cal1_adc")) {
        cal = (int8_t)(k[3] - '0');
        cal_adc = 1;
        lo = 0;
        hi = CAL_ADC_MAX;
    } else {
        send_error(b, tx, &f->seq, ERR_UNKNOWN, "config key ", k);
        return;
    }
    if (f->value_none || f->value < lo || f->value > hi) {
        send_error(b, tx, &f->seq, ERR_RANGE, k, " out of range");
        return;
    }
    if (!strcmp(k, "hb_ms")) {
        board_lock();
        b->hb_ms = (uint16_t)f->value;
        board_unlock();
    } else if (!strcmp(k, "stream")) {
        b->stream = (uint8_t)f->value;
    } else {
        cal_t c = b->cal;
        if (cal_adc) {
            c.adc[cal] = (uint16_t)f->value;
        } else {
            if (b->adc0_16 < 0.0f) {
                send_error(b, tx, &f->seq, ERR_RANGE, "no valid strain reading", 0);
                return;
            }
            c.adc[cal] = (uint16_t)(b->adc0_16 + 0.5f);
            c.ppm[cal] = f->value;
        }
        if (!cal_ok(&c)) {
            send_error(b, tx, &f->seq, ERR_RANGE, "calibration points closer than 1 LSB",
                       0);
            return;
        }
        b->cal = c;
        if (save)
            save(&c);
    }
    char *p = buf;
    *p++ = '$';
    p = put(p, "A,");
    p = fmt_u32(p, f->seq);
    *p++ = ',';
    p = put(p, k);
    *p++ = ',';
    p = fmt_u32(p, f->value);
    tx(buf, proto_finish(buf, (uint8_t)(p - buf - 1)));
}

void board_handle_rx(board_t *b, line_rx_t *rx, uint8_t event, uint32_t line_ms,
                     board_tx_fn tx, board_save_fn save)
{
    if (event == LINE_OVERFLOW) {
        send_error(b, tx, 0, ERR_OVERFLOW, "line longer than 160 bytes", 0);
        return;
    }
    if (event == LINE_NO_DOLLAR) {
        send_error(b, tx, 0, ERR_SYNTAX, "garbled", 0);
        return;
    }
    if (event != LINE_READY)
        return;
    if (rx->garbage) /* the tail of a cut line before this frame (e.g. a host reset) */
        send_error(b, tx, 0, ERR_SYNTAX, "garbage before the frame", 0);
    host_frame_t f;
    const char *why;
    uint8_t err = proto_decode_host(rx->buf, rx->len, &f, &why);
    if (err) {
        send_error(b, tx, 0, err, why, 0);
        return;
    }
    b->reset_flag = 0; /* the host has seen the board since its reset */
    char *p = buf;
    *p++ = '$';
    switch (f.type) {
    case 'V': {
        float v = f.volts;
        if (!(v >= 0.0f && v <= b->v_max)) { /* also NaN; inf > v_max */
            char t[40];
            char *q = put(t, "volts ");
            q = fmt_real_short(q, v);
            q = put(q, " outside 0..");
            q = fmt_real_short(q, b->v_max);
            *q = 0;
            send_error(b, tx, &f.seq, ERR_RANGE, t, 0);
            return;
        }
        uint16_t ocr = duty_counts(v, b->supply, PWM_TOP);
        float v_eff = v < b->supply ? v : b->supply;
        board_lock();
        b->v_cmd = v;
        b->seq_cmd = f.seq;
        b->have_cmd = 1;
        b->last_v_ms = line_ms;
        b->ocr_cmd = ocr;
        b->v_eff_cmd = v_eff;
        board_unlock();
        return;
    }
    case 'H':
        p = put(p, "K,");
        p = fmt_u32(p, f.seq);
        *p++ = ',';
        p = fmt_u32(p, b->tick);
        break;
    case 'Q':
        p = put(p, "I,");
        p = fmt_u32(p, f.seq);
        *p++ = ',';
        p = fmt_u32(p, PROTO_VERSION);
        p = put(p, "," BOARD_ID "," FIRMWARE_ID ",");
        p = fmt_u32(p, PERIOD_US);
        *p++ = ',';
        p = fmt_real_short(p, b->v_max);
        *p++ = ',';
        p = fmt_u32(p, b->hb_ms);
        break;
    case 'C':
        handle_config(b, &f, tx, save);
        return;
    default:
        return;
    }
    tx(buf, proto_finish(buf, (uint8_t)(p - buf - 1)));
}

/* ---- samples ---------------------------------------------------------------------- */

uint8_t board_sample(board_t *b, const tick_snap_t *s, char *out)
{
    const adc_tick_t *a = &s->adc;
    const float lsb = ADC_VREF / 1024.0f;
    uint8_t flags = s->flags;
    /* voltage held over the tick: constant, or cut by the heartbeat during it (then the
     * power-equivalent rms value) */
    float v_held = s->v_start;
    if (s->on_ms == 0)
        v_held = 0.0f;
    else if (s->on_ms < MS_PER_TICK)
        v_held = s->v_start * sqrtf((float)s->on_ms / (float)MS_PER_TICK);
    /* supply (mid-tread: +0.5 LSB) */
    float vs = NAN;
    if (a->n[2]) {
        vs = ((float)a->sum[2] / (float)a->n[2] + 0.5f) * lsb * SUPPLY_DIVIDER;
        b->supply = vs;
    }
    /* strain: a reading at a rail is a broken or unplugged sensor (pull-down: 0 V) */
    float strain = NAN;
    if (!a->n[0] || a->min0 <= SENSOR_RAIL_LO || a->max0 >= SENSOR_RAIL_HI ||
        !cal_ok(&b->cal)) {
        flags |= FLAG_SENSOR_FAULT;
        b->adc0_16 = -1.0f;
    } else {
        b->adc0_16 = (float)a->sum[0] * 16.0f / (float)a->n[0];
        strain = cal_strain(&b->cal, b->adc0_16);
    }
    /* current: the amplifier's RC filter gives the mean current duty * I_on; the wire's
     * rms current (the one of a DC voltage v_held on the same wire, so that the host's
     * V / I is the wire's resistance) is mean / sqrt(duty) = mean * vs / v_held */
    float current = NAN;
    if (a->n[1]) {
        float mean = (float)a->sum[1] / (float)a->n[1] * lsb / SHUNT_V_PER_A;
        current = (v_held > 0.0f && vs > 0.0f) ? mean * vs / v_held : mean;
        if (current > I_LIMIT) {
            board_lock();
            b->oc_hold = OC_HOLD_TICKS;
            board_unlock();
            flags |= FLAG_OVERCURRENT;
        }
    }
    recompute_duty(b); /* follow the supply */
    if (b->rx_error)
        flags |= FLAG_RX_ERROR;
    if (b->reset_flag)
        flags |= FLAG_RESET;
    b->rx_error = 0;
    if (!b->stream)
        return 0;
    char *p = out;
    *p++ = '$';
    p = put(p, "D,");
    p = fmt_u32(p, s->tick);
    *p++ = ',';
    p = fmt_real(p, strain, 6);
    *p++ = ',';
    p = fmt_real(p, current, 4);
    *p++ = ',';
    p = fmt_real(p, v_held, 6);
    *p++ = ',';
    p = fmt_hex8(p, flags);
    *p++ = ',';
    if (s->seq_valid)
        p = fmt_u32(p, s->seq);
    else
        p = put(p, "-1");
    return proto_finish(out, (uint8_t)(p - out - 1));
}
