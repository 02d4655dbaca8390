/* Protocol v1, board side (see sma_proto.h). Portable C99, no AVR headers. */
#include "sma_proto.h"

#include <stddef.h>

const char *const proto_err_code[] = {"", "CRC", "SYNTAX", "UNKNOWN", "RANGE", "OVERFLOW"};

/* CRC-8/SMBUS: polynomial 0x07, init 0, MSB first, no reflection, no final XOR
 * (PROTOCOL.md 2; check value crc8("123456789") = 0xF4). Bitwise: no 256-byte table. */
uint8_t proto_crc8(const uint8_t *p, uint8_t n)
{
    uint8_t c = 0;
    while (n--) {
        c ^= *p++;
        for (uint8_t i = 0; i < 8; i++)
            c = (c & 0x80) ? (uint8_t)((c << 1) ^ 0x07) : (uint8_t)(c << 1);
    }
    return c;
}

/* ---- formatting --------------------------------------------------------------------- */

/* powers of ten up to 1e10 are exact in float (5^10 < 2^24) */
static const float pow10_f[11] = {1e0f, 1e1f, 1e2f, 1e3f, 1e4f, 1e5f, 1e6f, 1e7f, 1e8f,
                                  1e9f, 1e10f};

char *fmt_u32(char *dst, uint32_t v)
{
    char tmp[10];
    uint8_t n = 0;
    do {
        tmp[n++] = (char)('0' + (uint8_t)(v % 10u));
        v /= 10u;
    } while (v);
    while (n)
        *dst++ = tmp[--n];
    return dst;
}

char *fmt_hex8(char *dst, uint8_t v)
{
    static const char hex[] = "0123456789ABCDEF";
    *dst++ = hex[v >> 4];
    *dst++ = hex[v & 15u];
    return dst;
}

static char *put(char *dst, const char *s)
{
    while (*s)
        *dst++ = *s++;
    return dst;
}

char *fmt_real(char *dst, float v, uint8_t decimals)
{
    if (v != v)
        return put(dst, "nan");
    if (v > 3.40282347e38f)
        return put(dst, "inf");
    if (v < -3.40282347e38f)
        return put(dst, "-inf");
    if (decimals > 9)
        decimals = 9;
    uint8_t neg = v < 0.0f;
    if (neg)
        v = -v;
    /* fewer decimals while the scaled value does not fit a uint32 */
    while (decimals > 0 && v * pow10_f[decimals] >= 4.0e9f)
        decimals--;
    if (v >= 4.0e9f) { /* d.dddddde<N> */
        int8_t e = 0;
        while (v >= 10.0f) {
            v /= 10.0f;
            e++;
        }
        if (neg)
            *dst++ = '-';
        dst = fmt_real(dst, v, 6);
        *dst++ = 'e';
        return fmt_u32(dst, (uint32_t)e);
    }
    uint32_t n = (uint32_t)(v * pow10_f[decimals] + 0.5f);
    if (neg && n)
        *dst++ = '-';
    /* the digits of n once (one 32-bit division per digit), then the point */
    char tmp[10];
    uint8_t nd = 0;
    do {
        tmp[nd++] = (char)('0' + (uint8_t)(n % 10u));
        n /= 10u;
    } while (n);
    while (nd <= decimals)
        tmp[nd++] = '0'; /* at least one digit before the point */
    while (nd) {
        if (nd == decimals)
            *dst++ = '.';
        *dst++ = tmp[--nd];
    }
    return dst;
}

char *fmt_real_short(char *dst, float v)
{
    char *start = dst;
    char *end = fmt_real(dst, v, 6);
    uint8_t has_dot = 0, has_e = 0;
    for (char *p = start; p < end; p++) {
        if (*p == '.')
            has_dot = 1;
        if (*p == 'e')
            has_e = 1;
    }
    if (!has_dot || has_e)
        return end;
    while (end[-1] == '0')
        end--;
    if (end[-1] == '.')
        end--;
    return end;
}

/* ---- parsing ------------------------------------------------------------------------ */

static uint8_t is_digit(char c) { return c >= '0' && c <= '9'; }

int parse_u32(const char *s, uint8_t n, uint32_t *out)
{
    if (n < 1 || n > 10)
        return -1;
    uint32_t v = 0;
    for (uint8_t i = 0; i < n; i++) {
        if (!is_digit(s[i]))
            return -1;
        uint8_t d = (uint8_t)(s[i] - '0');
        if (v > 429496729ul || (v == 429496729ul && d > 5))
            return -1; /* beyond 2^32 - 1 */
        v = v * 10u + d;
    }
    *out = v;
    return 0;
}

int parse_int(const char *s, uint8_t n, uint32_t *out, uint8_t *none)
{
    *none = 0;
    if (n >= 1 && s[0] == '-') {
        /* -1 is the only negative value; "-01", "-0" and the like are syntax errors
         * for the board's fields (Python's int() accepts them; none is ever sent) */
        uint32_t v;
        if (parse_u32(s + 1, (uint8_t)(n - 1), &v) != 0 || v != 1)
            return -1;
        *none = 1;
        *out = 0;
        return 0;
    }
    return parse_u32(s, n, out);
}

static uint8_t lower(char c) { return (uint8_t)((c >= 'A' && c <= 'Z') ? c + 32 : c); }

int parse_real(const char *s, uint8_t n, float *out)
{
    uint8_t i = 0, neg = 0;
    if (i < n && (s[i] == '+' || s[i] == '-')) {
        neg = s[i] == '-';
        i++;
    }
    if (n - i == 3) {
        uint8_t a = lower(s[i]), b = lower(s[i + 1]), c = lower(s[i + 2]);
        if (a == 'n' && b == 'a' && c == 'n') {
            *out = neg ? -(0.0f / 0.0f) : (0.0f / 0.0f);
            return 0;
        }
        if (a == 'i' && b == 'n' && c == 'f') {
            *out = neg ? -(1.0f / 0.0f) : (1.0f / 0.0f);
            return 0;
        }
    }
    uint32_t m = 0;
    int16_t exp10 = 0;
    uint8_t sig = 0, digits = 0;
    while (i < n && is_digit(s[i])) {
        digits++;
        if (m || s[i] != '0') {
            if (sig < 9) {
                m = m * 10u + (uint8_t)(s[i] - '0');
                sig++;
            } else {
                exp10++;
            }
        }
        i++;
    }
    if (i < n && s[i] == '.') {
        i++;
        while (i < n && is_digit(s[i])) {
            digits++;
            if (m || s[i] != '0') {
                if (sig < 9) {
                    m = m * 10u + (uint8_t)(s[i] - '0');
                    sig++;
                    exp10--;
                }
            } else {
                exp10--;
            }
            i++;
        }
    }
    if (!digits)
        return -1;
    if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        i++;
        uint8_t eneg = 0, ed = 0;
        int16_t e = 0;
        if (i < n && (s[i] == '+' || s[i] == '-')) {
            eneg = s[i] == '-';
            i++;
        }
        while (i < n && is_digit(s[i]) && ed < 4) {
            e = (int16_t)(e * 10 + (s[i] - '0'));
            ed++;
            i++;
        }
        if (ed < 1 || ed > 3)
            return -1;
        exp10 = (int16_t)(exp10 + (eneg ? -e : e));
    }
    if (i != n)
        return -1;
    float v = (float)m;
    if (m) {
        while (exp10 > 10 && v < 3.4e38f) {
            v *= 1e10f;
            exp10 -= 10;
        }
        if (exp10 > 10)
            v = 1.0f / 0.0f;
        else if (exp10 > 0)
            v *= pow10_f[exp10];
        while (exp10 < -10 && v > 0.0f) {
            v /= 1e10f;
            exp10 += 10;
        }
        if (exp10 < 0)
            v /= pow10_f[-exp10];
    }
    *out = neg ? -v : v;
    return 0;
}

static uint8_t word_char(char c)
{
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || is_digit(c) || c == '_' ||
           c == '.' || c == ':' || c == '/' || c == '+' || c == '-';
}

int is_word(const char *s, uint8_t n)
{
    if (n < 1 || n > KEY_MAX)
        return 0;
    for (uint8_t i = 0; i < n; i++)
        if (!word_char(s[i]))
            return 0;
    return 1;
}

/* ---- line assembler ------------------------------------------------------------------ */

void line_rx_init(line_rx_t *rx)
{
    rx->len = rx->total = rx->skipping = rx->garbage = 0;
}

uint8_t line_rx_byte(line_rx_t *rx, uint8_t byte)
{
    if (rx->skipping) {
        if (byte == '\n')
            rx->skipping = 0;
        return LINE_NONE;
    }
    if (byte == '\n') {
        uint8_t len = rx->len;
        rx->total = 0;
        rx->len = 0;
        if (len && rx->buf[len - 1] == '\r')
            len--; /* "\r\n" */
        if (!len)
            return rx->garbage ? LINE_NO_DOLLAR : LINE_NONE; /* empty lines are ignored */
        if (rx->buf[0] != '$')
            return LINE_NO_DOLLAR;
        rx->len = len; /* valid until the next byte is fed */
        return LINE_READY;
    }
    if (rx->total == 0) {
        rx->garbage = 0;
        rx->len = 0;
    }
    if (++rx->total >= PROTO_MAX_LINE) { /* 160 bytes and no '\n' yet */
        rx->skipping = 1;
        rx->len = rx->total = rx->garbage = 0;
        return LINE_OVERFLOW;
    }
    if (byte == '$') {
        if (rx->len)
            rx->garbage = 1; /* bytes before the last '$' of the line */
        rx->len = 0;
    }
    rx->buf[rx->len++] = (char)byte;
    return LINE_NONE;
}

/* ---- host frames --------------------------------------------------------------------- */

static uint8_t hexval(char c)
{
    if (c >= '0' && c <= '9')
        return (uint8_t)(c - '0');
    if (c >= 'A' && c <= 'F')
        return (uint8_t)(c - 'A' + 10);
    return 0xFF; /* lower case is refused (PROTOCOL.md 2) */
}

uint8_t proto_decode_host(const char *line, uint8_t len, host_frame_t *f, const char **why)
{
    *why = "garbled";
    if (len + 1u > PROTO_MAX_LINE) {
        *why = "overflow";
        return ERR_OVERFLOW;
    }
    if (len < 5 || line[0] != '$' || line[len - 3] != '*')
        return ERR_SYNTAX;
    const char *pl = line + 1;
    uint8_t pn = (uint8_t)(len - 4);
    for (uint8_t i = 0; i < pn; i++) {
        char c = pl[i];
        if (c < 0x20 || c > 0x7E || c == '$' || c == '*')
            return ERR_SYNTAX;
    }
    uint8_t h = hexval(line[len - 2]), l = hexval(line[len - 1]);
    if (h == 0xFF || l == 0xFF) {
        *why = "checksum not upper-case hex";
        return ERR_SYNTAX;
    }
    if (proto_crc8((const uint8_t *)pl, pn) != (uint8_t)((h << 4) | l)) {
        *why = "checksum";
        return ERR_CRC;
    }
    /* split the fields */
    uint8_t start[5], flen[5], nf = 0, s = 0;
    for (uint8_t i = 0; i <= pn; i++) {
        if (i == pn || pl[i] == ',') {
            if (nf < 5) {
                start[nf] = s;
                flen[nf] = (uint8_t)(i - s);
            }
            nf++;
            s = (uint8_t)(i + 1);
        }
    }
    if (flen[0] != 1) {
        *why = "frame type";
        return ERR_UNKNOWN;
    }
    char t = pl[0];
    uint8_t want;
    switch (t) {
    case 'V': want = 4; break;
    case 'H': case 'Q': want = 2; break;
    case 'C': want = 4; break;
    case 'D': case 'I': case 'A': case 'K': case 'E':
        *why = "not a host frame";
        return ERR_UNKNOWN;
    default:
        *why = "frame type";
        return ERR_UNKNOWN;
    }
    if (nf != want) {
        *why = "field count";
        return ERR_SYNTAX;
    }
    f->type = t;
    *why = "field syntax";
    if (parse_u32(pl + start[1], flen[1], &f->seq) != 0)
        return ERR_SYNTAX;
    if (t == 'V') {
        if (parse_int(pl + start[2], flen[2], &f->tick, &f->tick_none) != 0 ||
            parse_real(pl + start[3], flen[3], &f->volts) != 0)
            return ERR_SYNTAX;
    } else if (t == 'C') {
        if (!is_word(pl + start[2], flen[2]) ||
            parse_int(pl + start[3], flen[3], &f->value, &f->value_none) != 0)
            return ERR_SYNTAX;
        for (uint8_t i = 0; i < flen[2]; i++)
            f->key[i] = pl[start[2] + i];
        f->key[flen[2]] = 0;
    }
    *why = "";
    return ERR_NONE;
}

uint8_t proto_finish(char *buf, uint8_t payload_len)
{
    uint8_t crc = proto_crc8((const uint8_t *)buf + 1, payload_len);
    char *p = buf + 1 + payload_len;
    *p++ = '*';
    p = fmt_hex8(p, crc);
    *p++ = '\n';
    return (uint8_t)(p - buf);
}
