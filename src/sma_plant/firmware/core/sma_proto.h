/* Protocol v1 (src/sma_plant/PROTOCOL.md), board side: CRC-8/SMBUS, number formatting
 * without printf's float support, number parsing without strtod, the line assembler and
 * the decoder of host frames. Portable C99: no AVR headers (compiled on the host by the
 * unit tests). */
#ifndef SMA_PROTO_H
#define SMA_PROTO_H

#include <stdint.h>

#define PROTO_MAX_LINE 160u  /* bytes, '$' to '\n' inclusive */
#define PROTO_VERSION 1u

uint8_t proto_crc8(const uint8_t *p, uint8_t n);

/* Formatting: each writes at dst and returns the end (no terminating NUL). */
char *fmt_u32(char *dst, uint32_t v);
char *fmt_hex8(char *dst, uint8_t v);
/* v with `decimals` (0..9) fixed decimals, rounded half away from zero; "nan", "inf",
 * "-inf"; magnitudes beyond uint32 at that precision use fewer decimals, then d.ddddddeN */
char *fmt_real(char *dst, float v, uint8_t decimals);
/* as fmt_real with 6 decimals, trailing zeros (and a bare '.') removed: 1.5, 1, 0.0412 */
char *fmt_real_short(char *dst, float v);

/* Parsing of one field s[0..n): 0 on success, -1 on a syntax error (PROTOCOL.md 2). */
int parse_u32(const char *s, uint8_t n, uint32_t *out);
/* int: a uint, or -1 (*none = 1) */
int parse_int(const char *s, uint8_t n, uint32_t *out, uint8_t *none);
int parse_real(const char *s, uint8_t n, float *out);
int is_word(const char *s, uint8_t n);

/* Line assembler: feed bytes one by one. Keeps the line from its last '$'. */
enum { LINE_NONE = 0, LINE_READY, LINE_OVERFLOW, LINE_NO_DOLLAR };
typedef struct {
    char buf[PROTO_MAX_LINE];  /* the frame from its last '$' (no '\n', no '\r') */
    uint8_t len;               /* bytes in buf */
    uint8_t total;             /* bytes of the line so far (for the overflow check) */
    uint8_t skipping;          /* inside an over-long line: drop up to the next '\n' */
    uint8_t garbage;           /* bytes before the last '$' of this line */
} line_rx_t;

void line_rx_init(line_rx_t *rx);
/* LINE_READY: buf[0..len) holds "$...", rx->garbage tells whether bytes came before it;
 * LINE_OVERFLOW: a line reached 160 bytes without '\n' (the rest is skipped);
 * LINE_NO_DOLLAR: a non-empty line without '$'. Empty lines give LINE_NONE. */
uint8_t line_rx_byte(line_rx_t *rx, uint8_t byte);

/* Decoded host frame */
enum { ERR_NONE = 0, ERR_CRC, ERR_SYNTAX, ERR_UNKNOWN, ERR_RANGE, ERR_OVERFLOW };
extern const char *const proto_err_code[];  /* "", "CRC", "SYNTAX", ... */

#define KEY_MAX 32u
typedef struct {
    char type;             /* 'V', 'H', 'Q', 'C' */
    uint32_t seq;
    uint32_t tick;         /* V */
    uint8_t tick_none;     /* V: tick was -1 */
    float volts;           /* V */
    char key[KEY_MAX + 1]; /* C, NUL-terminated */
    uint32_t value;        /* C */
    uint8_t value_none;    /* C: value was -1 */
} host_frame_t;

/* Decode the frame line[0..len) ("$...*CC", no '\n'); ERR_NONE or the error code, with a
 * short text (PROTOCOL.md text charset) in *why. Range checks are the board's (not here). */
uint8_t proto_decode_host(const char *line, uint8_t len, host_frame_t *f, const char **why);

/* Close a frame: buf[0] = '$', payload in buf[1..1+payload_len); appends "*CC\n" and
 * returns the line length. */
uint8_t proto_finish(char *buf, uint8_t payload_len);

#endif
