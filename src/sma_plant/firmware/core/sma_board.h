/* The board's behaviour (PROTOCOL.md 3, 4, 6), portable: heartbeat state machine, command
 * handling and replies, sample lines, calibration of the strain sensor, the commanded
 * voltage to PWM duty mapping. No AVR headers: the firmware (avr/main.c) calls these
 * from its interrupts and main loop, the host unit tests call them directly.
 *
 * Concurrency (firmware): board_ms() and board_boundary() run in the 1 kHz timer
 * interrupt (short, no float); board_handle_rx() and board_sample() run in the main
 * loop and write what the interrupt reads only inside board_lock() / board_unlock(),
 * a few cycles each, so that the UART receive interrupt is never held off for long. */
#ifndef SMA_BOARD_H
#define SMA_BOARD_H

#include <stdint.h>

#include "board_config.h"
#include "sma_proto.h"

#define FLAG_WATCHDOG 0x01u
#define FLAG_RX_ERROR 0x02u
#define FLAG_SENSOR_FAULT 0x04u
#define FLAG_OVERCURRENT 0x08u
#define FLAG_OVERRUN 0x10u
#define FLAG_RESET 0x20u

#define HB_MS_MIN 10u
#define HB_MS_MAX 1000u
#define HB_MS_DEFAULT 50u
#define CAL_PPM_MAX 200000ul   /* calibration strains 0 .. 0.2 (ppm = 1e-6 strain) */
#define CAL_ADC_MAX 16368u     /* 1023 * 16: a 16-sample mean in 1/16 LSB */

/* Two-point calibration of the strain sensor on ADC0: strain ppm[i] at reading adc[i]
 * (the tick's mean ADC0 reading in 1/16 LSB). Stored in EEPROM by the firmware. */
typedef struct {
    uint16_t adc[2];
    uint32_t ppm[2];
} cal_t;

void cal_default(cal_t *c);
/* the two points are at least one LSB apart and in range */
uint8_t cal_ok(const cal_t *c);
/* strain [fraction] at the reading adc16 [1/16 LSB], linear through both points */
float cal_strain(const cal_t *c, float adc16);

/* One tick's ADC statistics, gathered by the ADC interrupt. */
typedef struct {
    uint32_t sum[3];  /* ADC0 strain, ADC1 current, ADC2 supply [LSB] */
    uint16_t n[3];
    uint16_t min0, max0;
} adc_tick_t;

void adc_tick_clear(adc_tick_t *a);
void adc_tick_add(adc_tick_t *a, uint8_t ch, uint16_t value);

/* Timer1 compare value for `volts` [V] on a supply of `vs` [V]: power, not amplitude, is
 * what heats the wire, so duty = (volts / vs)^2 (then the mean Joule power of the PWM,
 * duty * vs^2 / R, equals volts^2 / R). 0: output off; > top: always on (top + 1).
 * The pin is high for ocr counts of top + 1. */
uint16_t duty_counts(float volts, float vs, uint16_t top);

typedef struct {
    /* configuration */
    float v_max;
    uint16_t hb_ms;
    uint8_t stream;
    cal_t cal;
    /* latest valid command (main loop writes, timer interrupt reads) */
    float v_cmd;
    uint32_t seq_cmd;
    uint8_t have_cmd;        /* a valid V since power-up */
    uint32_t last_v_ms;      /* board ms of the latest valid V's arrival */
    uint16_t ocr_cmd;        /* duty_counts(v_cmd, supply) */
    float v_eff_cmd;         /* the voltage that duty gives: min(v_cmd, supply) */
    /* output (timer interrupt) */
    uint32_t now_ms;         /* board ms of the latest board_ms() */
    uint8_t fallback;        /* heartbeat fallback active: output off */
    uint16_t ocr_out;        /* applied compare value (0: off) */
    float v_out;             /* voltage applied since the last boundary */
    uint32_t seq_out;
    uint8_t seq_out_valid;
    uint8_t on_ms;           /* ms of the current tick with the output on */
    float v_tick_start;      /* voltage applied at the start of the current tick */
    uint8_t ms_in_tick;
    uint8_t wd_in_tick;      /* fallback active during part of the current tick */
    uint16_t oc_hold;        /* ticks left with the output held off after an overcurrent */
    uint32_t trips;          /* rising edges of the fallback */
    /* samples */
    uint32_t tick;           /* tick of the latest sample */
    uint8_t rx_error;        /* an E was sent since the previous sample */
    uint8_t reset_flag;      /* until the first valid host frame */
    uint8_t overrun;
    float supply;            /* latest measured supply [V] */
    float adc0_16;           /* latest strain reading [1/16 LSB] (-1: invalid) */
    uint32_t lines_dropped;  /* output lines dropped (transmit buffer full) */
} board_t;

/* Snapshot of a finished tick, taken at the boundary in the timer interrupt. */
typedef struct {
    uint32_t tick;
    float v_start;           /* voltage applied at the tick's start */
    uint8_t on_ms;           /* ms of the tick with the output on (cut by the heartbeat) */
    uint8_t flags;           /* WATCHDOG / OVERCURRENT / OVERRUN part */
    uint32_t seq;
    uint8_t seq_valid;
    adc_tick_t adc;
} tick_snap_t;

void board_init(board_t *b, const cal_t *stored /* NULL: defaults */);

/* every ms (timer interrupt), now_ms after the increment; returns 1 when the output
 * must be switched off at once (heartbeat fallback tripped: no valid V for hb_ms) */
uint8_t board_ms(board_t *b, uint32_t now_ms);

/* at each tick boundary (every MS_PER_TICK ms, after board_ms): snapshot the finished
 * tick into *snap and decide the output of the next one; returns the compare value
 * to apply (0: off) */
uint16_t board_boundary(board_t *b, const adc_tick_t *adc, tick_snap_t *snap);

/* Provided by the platform: a critical section against the timer interrupt (the
 * firmware: save SREG and cli; the host tests: nothing). Held for a few cycles only. */
void board_lock(void);
void board_unlock(void);

/* Output sink: one complete line. */
typedef void (*board_tx_fn)(const char *line, uint8_t len);
/* Called when a calibration point changed (the firmware writes EEPROM). */
typedef void (*board_save_fn)(const cal_t *c);

/* one item of the line assembler (LINE_* of line_rx_byte) */
/* line_ms: the board ms at which the line's '\n' arrived (the firmware stamps it in the
 * UART receive interrupt, so that the heartbeat counts from the arrival, not from when
 * the main loop got to the line) */
void board_handle_rx(board_t *b, line_rx_t *rx, uint8_t event, uint32_t line_ms,
                     board_tx_fn tx, board_save_fn save);

/* the sample line of a finished tick: measurements, flags, D line; returns the line
 * length written into out (>= PROTO_MAX_LINE bytes), 0 when streaming is off */
uint8_t board_sample(board_t *b, const tick_snap_t *s, char *out);

#endif
