/* Servo board firmware: the controller side of cauto_opt/drive/protocol.py on an ATmega328P.
 *
 *   UART 115200 8N1, servo 1..4 on D4..D7 (PD4..PD7), status LED on D13 (PB5)
 *
 * Interrupts: the PWM timer (pwm.c) and two short UART ones (received byte into a ring buffer,
 * next byte of a reply out); the PWM edges do not move with them (see pwm.c).
 * Main loop: assemble received bytes into lines, handle complete lines (link.c), queue the
 * replies, take a sensor sample at every sample tick of a session and queue its D line (sense.c;
 * I2C polled, every wait bounded), run the link watchdog at every PWM frame, kick the hardware watchdog (a stuck main
 * loop resets the board: every output goes low, the servos go limp), and sleep until the next
 * interrupt.
 */
#include <avr/io.h>
#include <avr/interrupt.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "clock.h"
#include "config.h"
#include "link.h"
#include "protocol_consts.h"
#include "pwm.h"
#include "sense.h"

#define UBRR_VALUE ((F_CPU + 4UL * PROTO_BAUDRATE) / (8UL * PROTO_BAUDRATE) - 1UL) /* U2X */
#define FRAME_MS (1000u / PROTO_PWM_HZ)
/* frames counted after the last valid line before the watchdog fires (see config.h) */
#define LINK_TIMEOUT_FRAMES ((LINK_TIMEOUT_MS + FRAME_MS - 1u) / FRAME_MS)
#define LED_BLINK_FRAMES 10u
#define TX_SIZE 256u /* power of two, at most 256 */
#define RX_SIZE 128u /* power of two */

static char line[PROTO_MAX_LINE_BYTES];
static uint8_t line_len;
static uint8_t line_overflow;
static char tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;
static char sample_line[SENSE_LINE_MAX];
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static uint8_t rx_lost; /* bytes dropped on a full buffer: the line is refused */
static volatile uint8_t rx_overrun;
static struct link link_state;

/* Clear the reset flags and stop a watchdog left running by a watchdog reset, before main. */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    MCUSR = 0;
    wdt_disable();
}

static void uart_init(void)
{
    UCSR0A = (1 << U2X0); /* before UBRR0: simavr derives its byte time when UBRR0 is written */
    UBRR0H = (uint8_t)(UBRR_VALUE >> 8);
    UBRR0L = (uint8_t)UBRR_VALUE;
    UCSR0C = (1 << UCSZ01) | (1 << UCSZ00); /* 8N1 */
    UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);
}

ISR(USART_RX_vect)
{
    uint8_t c = UDR0;
    uint8_t h = rx_head, n = (uint8_t)((h + 1u) & (RX_SIZE - 1u));
    if (n != rx_tail) {
        rx_buf[h] = c;
        rx_head = n;
    } else {
        rx_overrun = 1;
    }
}

ISR(USART_UDRE_vect)
{
    uint8_t t = tx_tail;
    if (t != tx_head) {
        UDR0 = (uint8_t)tx_buf[t];
        tx_tail = (uint8_t)((t + 1u) & (TX_SIZE - 1u));
    } else {
        UCSR0B &= (uint8_t)~(1 << UDRIE0);
    }
}

/* Queue a reply line (a reply is shorter than TX_SIZE; the host waits for it before sending
 * more, so the queue is empty whenever a line is handled). */
static void tx_line(const char *s)
{
    uint8_t h = tx_head;
    for (;; s++) {
        char c = *s ? *s : '\n';
        uint8_t n = (uint8_t)((h + 1u) & (TX_SIZE - 1u));
        while (n == tx_tail) /* full: wait for the UDRE interrupt */
            ;
        tx_buf[h] = c;
        h = n;
        tx_head = h;
        if (c == '\n')
            break;
    }
    UCSR0B |= (1 << UDRIE0);
}

/* Free bytes in the transmit queue. */
static uint8_t tx_room(void)
{
    return (uint8_t)((uint8_t)(tx_tail - tx_head - 1u) & (TX_SIZE - 1u));
}

/* Queue a D line only if a reply still fits behind it: replies never wait for samples, and the
 * main loop never waits for the UART because of a sample (a sample without room is dropped; its
 * number is used up, the host sees the gap). */
static void tx_sample(const char *s)
{
    uint8_t n = 0;
    while (s[n])
        n++;
    if ((uint16_t)n + 1u + LINK_REPLY_MAX + 1u <= tx_room())
        tx_line(s);
}

static void led(uint8_t on)
{
    if (on)
        PORTB |= (1 << LED_BIT);
    else
        PORTB &= (uint8_t)~(1 << LED_BIT);
}

static void show_state(void)
{
    if (link_state.state != LINK_LOST) /* blinking: done by the main loop */
        led(link_session_open(&link_state));
}

static uint16_t silent_frames;

static void handle_line(void)
{
    char reply[LINK_REPLY_MAX];
    uint16_t pulses[N_CHANNELS];
    uint8_t r;
    if (line_overflow || rx_lost) {
        link_too_long(reply);
        r = 0;
    } else {
        r = link_line(&link_state, line, line_len, reply, pulses);
    }
    if (r & LINK_PULSES)
        pwm_set(pulses, (uint8_t)((1u << link_state.channels) - 1u)); /* before the A goes out */
    if (r & LINK_ACCEPTED) {
        silent_frames = 0;
        if (line[0] == PROTO_KIND_HANDSHAKE)
            sense_restart();
    }
    tx_line(reply);
    show_state();
}

static void on_byte(char c)
{
    if (c == '\n') {
        handle_line();
        line_len = 0;
        line_overflow = 0;
        rx_lost = 0;
    } else if (line_len < PROTO_MAX_LINE_BYTES - 1u) { /* the newline counts towards the limit */
        line[line_len++] = c;
    } else {
        line_overflow = 1;
    }
}

int main(void)
{
    DDRB |= (1 << LED_BIT);
    led(0);
    link_init(&link_state, 0);
    uart_init();
    pwm_init();
    clock_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();
    sense_init(); /* received bytes wait in the ring buffer meanwhile */
    link_init(&link_state, sense_token());
    wdt_enable(WDTO_250MS);

    uint8_t seen = pwm_frames;
    uint8_t seen_samples = clock_samples;
    uint8_t blink = 0;
    for (;;) {
        wdt_reset();
        while (rx_tail != rx_head) {
            if (rx_overrun) { /* bytes were lost before these: refuse the line they belong to */
                rx_overrun = 0;
                rx_lost = 1;
            }
            char c = (char)rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
            on_byte(c);
        }
        uint8_t tick = clock_samples;
        if (tick != seen_samples) {
            uint8_t d = (uint8_t)(tick - seen_samples);
            seen_samples = tick;
            if (link_session_open(&link_state) && sense_any()) {
                sense_skip((uint8_t)(d - 1u));
                sense_sample(sample_line);
                tx_sample(sample_line);
            }
        }
        uint8_t now = pwm_frames;
        if (now != seen) {
            uint8_t d = (uint8_t)(now - seen);
            seen = now;
            silent_frames = (silent_frames > 60000u) ? silent_frames : (uint16_t)(silent_frames + d);
            if (link_session_open(&link_state) && silent_frames > LINK_TIMEOUT_FRAMES) {
                link_timeout(&link_state);
                led(0);
                blink = 0;
            } else if (link_state.state == LINK_LOST) {
                blink = (uint8_t)(blink + d);
                if (blink >= LED_BLINK_FRAMES) {
                    blink = 0;
                    PINB = (1 << LED_BIT); /* toggle */
                }
            } else {
                show_state();
            }
        }
        /* sleep until the next interrupt (a received byte, a PWM edge); sei + sleep is atomic */
        cli();
        if (rx_tail == rx_head && pwm_frames == seen && clock_samples == seen_samples) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
