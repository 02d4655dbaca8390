/* Hardware-in-the-loop harness: runs the unmodified firmware ELF (build/firmware/
 * sma_board.elf) on simavr's ATmega328P at 16 MHz, paced to real time, with
 *
 *   - its UART0 on a pseudo-terminal (simavr's parts library, uart_pty), the path sent
 *     to the bridge ("P <path>"); the driver opens it (or the bridge's symlink to it);
 *   - its PWM duty on the gate pin OC1A (PB1), integrated over each step from the
 *     timer and port registers (see gate_duty() for why not from the pin's edges);
 *   - its ADC inputs ADC0..2 fed with the values the bridge (python -m sma_plant.hil,
 *     the plant model sma_plant.model.Actuator) computes.
 *
 * Protocol with the bridge on stdin / stdout (text lines; simavr's own messages go to
 * stderr): every 5 ms of emulated time the harness writes
 *     S <k> <t_ns> <duty> <span_cycles> <duty_now> <last_rx_nl_ns> <last_on_ns>
 *       <resets> <lag_us> <rx_bytes>
 * (emulated time at the end of step k, the gate's mean duty over the step and the step's
 * length in cycles, the duty now, the emulated time the last '\n' for the MCU ended on
 * the wire and of the last instant the gate was driven (-1: never), MCU resets so far,
 * how far the emulation lags the wall clock, bytes delivered to the MCU); the bridge
 * answers each with
 *     A <mv0> <mv1> <mv2> [R<n>]
 * (ADC0..2 inputs in mV; R<n>: reset the MCU when it has sent n bytes of its next line,
 * to test a reset mid-line). The answers are pipelined: the MCU keeps the wall clock and
 * uses the newest answer; it waits only when MAX_AHEAD answers are outstanding. With --tap FILE every line the MCU sends
 * is written there as "<t_ns> <line>".
 *
 * Usage: sma_hil_harness ELF [--tap FILE] [--no-pace]
 */
#define _GNU_SOURCE
#include <errno.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <sys/select.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_timer.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_time.h"
#include "uart_pty.h"

#define F_CPU 16000000u
#define STEP_NS 5000000ull
#define STEP_CYCLES (F_CPU / 200u)
#define POLL_CYCLES 400u /* 25 us: the COM1A1 / DDR / PORT state is re-read this often */

/* ATmega328P data-space addresses */
#define A_DDRB 0x24
#define A_PORTB 0x25
#define A_TCCR1A 0x80
#define A_ICR1L 0x86
#define A_ICR1H 0x87
#define A_OCR1AL 0x88
#define A_OCR1AH 0x89
#define COM1A1 7
#define PB1 1

static avr_t *avr;
static uart_pty_t pty;
static FILE *proto;      /* to the bridge (the original stdout) */
static FILE *tap;
static volatile sig_atomic_t stop;

/* Gate duty integration. simavr 1.6 does not reproduce the pulse width of timer 1's
 * fast PWM (mode 14) on OC1A: it sets and clears the compare output in the same cycle at
 * each overflow. So the harness reads what the waveform generator is told, the timer
 * registers, every POLL_CYCLES (25 us): while COM1A1 connects OC1A to the pin, the
 * gate's duty is (OCR1A + 1) / (ICR1 + 1) (high from BOTTOM through the compare match);
 * while disconnected, the pin is PORTB1 (when DDRB1 makes it an output; an input pin is
 * held low by the gate pull-down). The integral over a step is exact up to the 25 us
 * resolution of a change (the firmware changes the duty at tick boundaries and when the
 * heartbeat cuts it). */
static double duty_acc;            /* sum of duty * cycles over the step */
static double duty_now;            /* the instantaneous duty at the last poll */
static avr_cycle_count_t duty_since, last_on;
static int ever_on;

static double gate_duty(void)
{
    if (!(avr->data[A_DDRB] & (1u << PB1)))
        return 0.0;
    if (avr->data[A_TCCR1A] & (1u << COM1A1)) {
        unsigned ocr = avr->data[A_OCR1AL] | (avr->data[A_OCR1AH] << 8);
        unsigned top = avr->data[A_ICR1L] | (avr->data[A_ICR1H] << 8);
        if (ocr >= top)
            return 1.0;
        return (ocr + 1.0) / (top + 1.0);
    }
    return (avr->data[A_PORTB] >> PB1) & 1u ? 1.0 : 0.0;
}

static void duty_update(void)
{
    avr_cycle_count_t now = avr->cycle;
    duty_acc += duty_now * (double)(now - duty_since);
    if (duty_now > 0.0)
        last_on = now;
    duty_since = now;
    duty_now = gate_duty();
    if (duty_now > 0.0)
        ever_on = 1;
}

static avr_cycle_count_t poll_timer(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)param;
    duty_update();
    return when + POLL_CYCLES;
}

/* UART taps */
static avr_cycle_count_t last_rx_nl;
static int rx_nl_seen;
static unsigned long long rx_bytes;
static char tx_line[256];
static unsigned tx_len;
static int reset_after = -1;      /* reset when this many bytes of a line were sent */
static int reset_armed, reset_pending, resets;

/* uart_pty hands bytes to the UART in bursts (every 1 ms of emulated time); on the wire
 * they arrive back to back at the baud rate, as simavr's UART then receives them. The
 * time a line was received is the end of its '\n' on the wire: the queue is modelled
 * with simavr's byte time at 500000 baud (UBRR 3, U2X: 32 cycles per bit, 11 bits as
 * simavr counts them). */
#define BYTE_CYCLES 352u
static avr_cycle_count_t wire_free;

static void uart_in_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    rx_bytes++;
    avr_cycle_count_t start = avr->cycle > wire_free ? avr->cycle : wire_free;
    wire_free = start + BYTE_CYCLES;
    if ((value & 0xFF) == '\n') {
        last_rx_nl = wire_free;
        rx_nl_seen = 1;
    }
}

static uint64_t cyc_ns(avr_cycle_count_t c) { return (uint64_t)c * 1000ull / 16ull; }

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    char c = (char)(value & 0xFF);
    if (tx_len < sizeof(tx_line) - 1)
        tx_line[tx_len++] = c;
    if (reset_armed && (int)tx_len >= reset_after && tx_line[0] == '$') {
        reset_armed = 0;
        reset_pending = 1; /* done between instructions, in the main loop */
    }
    if (c == '\n') {
        if (tap) {
            tx_line[tx_len] = 0;
            fprintf(tap, "%llu %s", (unsigned long long)cyc_ns(avr->cycle), tx_line);
            fflush(tap);
        }
        tx_len = 0;
    }
}

static void on_signal(int sig)
{
    (void)sig;
    stop = 1;
}

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

static void no_sleep(avr_t *a, avr_cycle_count_t howlong)
{
    (void)a;
    (void)howlong; /* the harness paces the emulation itself */
}

static avr_irq_t *adc_irq[3];

#define MAX_AHEAD 40 /* steps (200 ms) the MCU may run ahead of the model's answers */
static int outstanding; /* S lines sent, not answered yet */
static char rbuf[4096];
static size_t rlen;

/* Apply one reply line "A <mv0> <mv1> <mv2> [R<n>]" if one is complete (after reading
 * what stdin has; with `blocking`, wait for one). 1: applied, 0: none yet, -1: EOF. */
static int read_reply(int blocking)
{
    for (;;) {
        char *nl = memchr(rbuf, '\n', rlen);
        if (nl) {
            *nl = 0;
            unsigned mv[3];
            char extra[32] = "";
            int n = sscanf(rbuf, "A %u %u %u %31s", &mv[0], &mv[1], &mv[2], extra);
            size_t used = (size_t)(nl - rbuf) + 1;
            memmove(rbuf, rbuf + used, rlen - used);
            rlen -= used;
            if (n < 3) {
                fprintf(stderr, "harness: bad reply from the bridge\n");
                return -1;
            }
            for (int ch = 0; ch < 3; ch++)
                avr_raise_irq(adc_irq[ch], mv[ch]);
            if (n == 4 && extra[0] == 'R') {
                reset_after = atoi(extra + 1);
                reset_armed = 1;
                tx_len = 0;
            }
            return 1;
        }
        fd_set rs;
        FD_ZERO(&rs);
        FD_SET(0, &rs);
        struct timeval tv = {0, 0};
        int r = select(1, &rs, NULL, NULL, blocking ? NULL : &tv);
        if (r < 0 && errno == EINTR)
            return stop ? -1 : 0;
        if (r <= 0)
            return r < 0 ? -1 : 0;
        if (rlen >= sizeof(rbuf) - 1)
            return -1;
        ssize_t k = read(0, rbuf + rlen, sizeof(rbuf) - 1 - rlen);
        if (k <= 0)
            return -1;
        rlen += (size_t)k;
    }
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    const char *tap_path = NULL;
    int pace = 1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--tap") && i + 1 < argc)
            tap_path = argv[++i];
        else if (!strcmp(argv[i], "--no-pace"))
            pace = 0;
        else
            elf = argv[i];
    }
    if (!elf) {
        fprintf(stderr, "usage: %s ELF [--tap FILE] [--no-pace]\n", argv[0]);
        return 2;
    }
    /* keep stdout for the bridge; simavr and uart_pty print on stdout: send it to stderr */
    int proto_fd = dup(1);
    dup2(2, 1);
    proto = fdopen(proto_fd, "w");
    if (tap_path && !(tap = fopen(tap_path, "w"))) {
        perror(tap_path);
        return 1;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, on_signal);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof(fw));
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "harness: cannot read %s\n", elf);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "harness: simavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    fw.frequency = F_CPU;
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU;
    avr->vcc = avr->avcc = avr->aref = 5000; /* mV: the ADC reference is AVCC = 5 V */
    avr->sleep = no_sleep;
    avr->log = LOG_WARNING;

    uart_pty_init(avr, &pty);
    uart_pty_connect(&pty, '0');
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                            uart_in_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out_hook, NULL);
    for (int ch = 0; ch < 3; ch++)
        adc_irq[ch] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch);
    avr_cycle_timer_register(avr, POLL_CYCLES, poll_timer, NULL);

    fprintf(proto, "P %s\n", pty.pty.slavename);
    fflush(proto);

    uint64_t t0 = mono_ns();
    avr_cycle_count_t step_start = avr->cycle;
    for (uint64_t k = 0; !stop; k++) {
        avr_cycle_count_t target = (avr_cycle_count_t)(k + 1) * STEP_CYCLES;
        while (avr->cycle < target && !stop) {
            int state = avr_run(avr);
            if (reset_pending) {
                reset_pending = 0;
                avr_reset(avr);
                resets++;
                avr_cycle_timer_register(avr, POLL_CYCLES, poll_timer, NULL);
                duty_update();
            }
            if (state == cpu_Done || state == cpu_Crashed) {
                fprintf(stderr, "harness: the MCU stopped (state %d) at cycle %llu\n", state,
                        (unsigned long long)avr->cycle);
                return 1;
            }
        }
        duty_update();
        avr_cycle_count_t span = avr->cycle - step_start;
        double duty = span ? duty_acc / (double)span : 0.0;
        duty_acc = 0.0;
        step_start = avr->cycle;
        uint64_t t_ns = cyc_ns(avr->cycle);
        int64_t lag_us = 0;
        if (pace) {
            uint64_t wall = t0 + t_ns;
            uint64_t now = mono_ns();
            if (now < wall) {
                struct timespec ts = {(time_t)(wall / 1000000000ull),
                                      (long)(wall % 1000000000ull)};
                clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
            } else {
                lag_us = (int64_t)((now - wall) / 1000u);
            }
        }
        fprintf(proto, "S %llu %llu %.9f %llu %.9f %lld %lld %d %lld %llu\n",
                (unsigned long long)k, (unsigned long long)t_ns, duty,
                (unsigned long long)span, duty_now,
                rx_nl_seen ? (long long)cyc_ns(last_rx_nl) : -1LL,
                ever_on ? (long long)cyc_ns(duty_now > 0.0 ? avr->cycle : last_on) : -1LL,
                resets, (long long)lag_us, rx_bytes);
        fflush(proto);
        outstanding++;
        /* the replies are pipelined: the MCU does not wait for the model (it runs on the
         * wall clock); the ADC inputs of a step are the latest the bridge has answered,
         * at most MAX_AHEAD steps old (beyond that the harness waits for the bridge) */
        while (outstanding > 0) {
            int blocking = outstanding > MAX_AHEAD;
            int got = read_reply(blocking);
            if (got < 0)
                goto done; /* the bridge is gone */
            if (got == 0)
                break;
            outstanding--;
        }
    }
done:
    /* no uart_pty_stop(): its thread may be blocked writing to a pty nobody reads */
    fflush(proto);
    _exit(0);
    return 0;
}
