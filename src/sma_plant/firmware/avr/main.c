/* SMA actuator board, reference firmware for the ATmega328P at 16 MHz (Arduino Uno /
 * Nano). Protocol v1: src/sma_plant/PROTOCOL.md; wiring, parts and calibration:
 * firmware/WIRING.md. This file is the hardware glue only; the behaviour (parser,
 * heartbeat, samples, calibration) is the portable core in core/.
 *
 *   UART0     500000 baud 8N1 (U2X, UBRR = 3: exact on 16 MHz); driver baudrate:=500000
 *   Timer2    CTC 1 kHz (16 MHz / 128 / 125): the board's ms, the heartbeat check, and
 *             every 5th ms the 200 Hz sample tick boundary
 *   Timer1    fast PWM, TOP = ICR1 = 7999 (2 kHz), OC1A = PB1 (Arduino D9) -> MOSFET gate;
 *             0 V disconnects OC1A and drives the pin low (no OCR = 0 spike)
 *   ADC       AVCC reference, /128 (125 kHz), single conversions in the interrupt in turn
 *             on ADC0 (strain sensor), ADC1 (shunt amplifier), ADC2 (supply divider):
 *             ~3200 readings per channel per second, ~16 per tick, averaged per tick
 *   EEPROM    the strain calibration (magic, version, cal_t, CRC-8)
 *   Watchdog  60 ms, fed by the main loop only while the timer interrupt runs: a hung
 *             firmware resets the MCU, whose pins float at reset; the gate pull-down
 *             then keeps the MOSFET off
 *   PB5 (D13) LED on while the output is armed (no heartbeat fallback)
 */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <util/atomic.h>

#include "../core/sma_board.h"

#define BAUD_UBRR 3u /* 16e6 / (8 * 500000) - 1, exact */

/* ---- the watchdog survives a reset: switch it off first thing --------------------- */
uint8_t mcusr_at_reset __attribute__((section(".noinit")));
void early_wdt_off(void) __attribute__((naked, used, section(".init3")));
void early_wdt_off(void)
{
    mcusr_at_reset = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* ---- shared state -------------------------------------------------------------------- */
static board_t B;
static volatile uint32_t ms_now;
static volatile uint8_t timer_alive;
static uint8_t ms_div;
static adc_tick_t adc_acc;           /* the running tick (ADC interrupt) */
static tick_snap_t snap;             /* the finished tick (timer -> main) */
static volatile uint8_t snap_ready;
static volatile uint8_t adc_ch;

void board_lock(void) { cli(); }
void board_unlock(void) { sei(); } /* only called from the main loop (interrupts on) */

/* ---- UART ------------------------------------------------------------------------------ */
#define RX_SIZE 128u  /* powers of two; 2.5 ms of input at 500000 baud, more than the
                       * main loop's longest job (a sample line, about 1 ms) */
#define TX_SIZE 192u
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t rx_overflow;
/* arrival ms (low 16 bits) of each '\n' in rx_buf, in order: the heartbeat counts from
 * a V's arrival, not from when the main loop got to it */
#define NL_SIZE 16u
static volatile uint16_t nl_ms[NL_SIZE];
static volatile uint8_t nl_head, nl_tail;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if (status & ((1 << FE0) | (1 << DOR0)))
        c = 0x01; /* a framing or overrun error: a byte no frame may contain */
    if (next == rx_tail) {
        rx_overflow = 1; /* the line in progress will fail its checksum */
        return;
    }
    rx_buf[rx_head] = c;
    rx_head = next;
    if (c == '\n') {
        uint8_t n = (uint8_t)((nl_head + 1u) & (NL_SIZE - 1u));
        if (n == nl_tail) /* cannot happen: 16 lines of >= 8 bytes fill rx_buf */
            nl_tail = (uint8_t)((nl_tail + 1u) & (NL_SIZE - 1u));
        nl_ms[nl_head] = (uint16_t)ms_now;
        nl_head = n;
    }
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~(1 << UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)(tx_tail + 1u >= TX_SIZE ? 0u : tx_tail + 1u);
}

/* queue a whole line or nothing: never block the loop on the host */
static void tx_line(const char *line, uint8_t len)
{
    uint8_t head = tx_head, tail = tx_tail;
    uint16_t used = head >= tail ? (uint16_t)(head - tail)
                                 : (uint16_t)(TX_SIZE - tail + head);
    if (used + len >= TX_SIZE) {
        B.lines_dropped++;
        return;
    }
    uint8_t h = tx_head;
    for (uint8_t i = 0; i < len; i++) {
        tx_buf[h] = (uint8_t)line[i];
        h = (uint8_t)(h + 1u >= TX_SIZE ? 0u : h + 1u);
    }
    tx_head = h;
    UCSR0B |= (1 << UDRIE0);
}

/* ---- PWM ------------------------------------------------------------------------------- */
static void pwm_apply(uint16_t ocr)
{
    if (ocr == 0) { /* off: OC1A disconnected, pin low */
        TCCR1A &= (uint8_t)~(1 << COM1A1);
        PORTB &= (uint8_t)~(1 << PB1);
        PORTB &= (uint8_t)~(1 << PB5);
    } else if (ocr > PWM_TOP) { /* always on */
        TCCR1A &= (uint8_t)~(1 << COM1A1);
        PORTB |= (1 << PB1) | (1 << PB5);
    } else { /* high for ocr counts of TOP + 1 */
        OCR1A = ocr - 1u;
        TCCR1A |= (1 << COM1A1);
        PORTB |= (1 << PB5);
    }
}

/* ---- timer: ms, heartbeat, tick boundary ----------------------------------------------- */
ISR(TIMER2_COMPA_vect)
{
    uint32_t now = ms_now + 1u;
    ms_now = now;
    timer_alive = 1;
    if (board_ms(&B, now))
        pwm_apply(0); /* heartbeat fallback: off at once, not at the next boundary */
    if (++ms_div >= MS_PER_TICK) {
        ms_div = 0;
        if (snap_ready)
            B.overrun = 1; /* the main loop did not take the previous sample in time */
        uint16_t ocr = board_boundary(&B, &adc_acc, &snap);
        adc_tick_clear(&adc_acc);
        pwm_apply(ocr);
        snap_ready = 1;
    }
}

/* ---- ADC ------------------------------------------------------------------------------- */
ISR(ADC_vect)
{
    uint16_t v = ADC;
    uint8_t ch = adc_ch;
    adc_tick_add(&adc_acc, ch, v);
    ch = (uint8_t)(ch >= 2 ? 0 : ch + 1);
    adc_ch = ch;
    ADMUX = (uint8_t)((1 << REFS0) | ch);
    ADCSRA |= (1 << ADSC);
}

/* ---- EEPROM ------------------------------------------------------------------------------ */
typedef struct {
    uint8_t magic[2];
    uint8_t version;
    cal_t cal;
    uint8_t crc;
} ee_cal_t;
static ee_cal_t EEMEM ee_cal;

static uint8_t ee_crc(const ee_cal_t *e)
{
    return proto_crc8((const uint8_t *)e, (uint8_t)(sizeof(*e) - 1u));
}

static void save_cal(const cal_t *c)
{
    ee_cal_t e = {{'S', 'C'}, 1, *c, 0};
    e.crc = ee_crc(&e);
    eeprom_update_block(&e, &ee_cal, sizeof(e));
}

static uint8_t load_cal(cal_t *c)
{
    ee_cal_t e;
    eeprom_read_block(&e, &ee_cal, sizeof(e));
    if (e.magic[0] != 'S' || e.magic[1] != 'C' || e.version != 1 || e.crc != ee_crc(&e))
        return 0;
    *c = e.cal;
    return 1;
}

/* ---- main ---------------------------------------------------------------------------------- */
int main(void)
{
    cal_t cal;
    board_init(&B, load_cal(&cal) ? &cal : 0);
    static line_rx_t lrx; /* static: the stack stays small (2 KB of RAM in all) */
    line_rx_init(&lrx);
    adc_tick_clear(&adc_acc);

    /* outputs: gate low first, LED */
    PORTB &= (uint8_t)~((1 << PB1) | (1 << PB5));
    DDRB |= (1 << PB1) | (1 << PB5);
    /* Timer1: fast PWM mode 14 (TOP = ICR1), no prescaler, OC1A disconnected */
    ICR1 = PWM_TOP;
    OCR1A = 0;
    TCCR1A = (1 << WGM11);
    TCCR1B = (1 << WGM13) | (1 << WGM12) | (1 << CS10);
    /* Timer2: CTC, /128, OCR2A = 124: 1 kHz */
    TCCR2A = (1 << WGM21);
    TCCR2B = (1 << CS22) | (1 << CS20);
    OCR2A = 124;
    TIMSK2 = (1 << OCIE2A);
    /* UART0: 500000 baud, U2X, 8N1 */
    UCSR0A = (1 << U2X0); /* before UBRR: simavr derives its byte time at the UBRR write */
    UBRR0H = 0;
    UBRR0L = BAUD_UBRR;
    UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);
    UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);
    /* ADC: AVCC, /128, interrupt; digital input buffers off on ADC0..2 */
    DIDR0 = (1 << ADC0D) | (1 << ADC1D) | (1 << ADC2D);
    adc_ch = 0;
    ADMUX = (1 << REFS0);
    ADCSRA = (1 << ADEN) | (1 << ADIE) | (1 << ADPS2) | (1 << ADPS1) | (1 << ADPS0);
    ADCSRA |= (1 << ADSC);

    wdt_enable(WDTO_60MS);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();

    static char line[PROTO_MAX_LINE];
    for (;;) {
        if (timer_alive) { /* feed the watchdog only while the timer interrupt runs */
            timer_alive = 0;
            wdt_reset();
        }
        uint8_t busy = 0;
        while (rx_tail != rx_head) {
            uint8_t c = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
            if (rx_overflow) { /* bytes were lost: this line is corrupt */
                rx_overflow = 0;
                line_rx_byte(&lrx, 0x01); /* a byte no frame may contain */
            }
            uint32_t line_ms = 0;
            if (c == '\n') {
                uint32_t now;
                uint16_t t16 = 0;
                ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
                {
                    now = ms_now;
                    if (nl_tail != nl_head) {
                        t16 = nl_ms[nl_tail];
                        nl_tail = (uint8_t)((nl_tail + 1u) & (NL_SIZE - 1u));
                    } else {
                        t16 = (uint16_t)now;
                    }
                }
                line_ms = now - (uint16_t)((uint16_t)now - t16);
            }
            uint8_t ev = line_rx_byte(&lrx, c);
            if (ev != LINE_NONE)
                board_handle_rx(&B, &lrx, ev, line_ms, tx_line, save_cal);
            busy = 1;
        }
        if (snap_ready) {
            tick_snap_t s;
            ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
            {
                s = snap;
                snap_ready = 0;
            }
            uint8_t n = board_sample(&B, &s, line);
            if (n)
                tx_line(line, n);
            busy = 1;
        }
        if (!busy) {
            cli();
            if (rx_tail == rx_head && !snap_ready) {
                sleep_enable();
                sei();
                sleep_cpu(); /* woken by any interrupt */
                sleep_disable();
            } else {
                sei();
            }
        }
    }
}
