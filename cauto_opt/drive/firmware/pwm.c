/* Servo pulses from Timer1 (prescaler 8, 0.5 us per tick), free running.
 *
 * A 20 ms frame is N_CHANNELS + 1 slots: the pulse of servo 1, then servo 2, ..., then the gap
 * that completes the frame (FRAME_TICKS in total, so the frame period is exact). Each slot starts
 * at an exact timer tick `edge`; the slot lengths add up, so edges do not drift. The whole servo
 * port is written in one instruction, so the falling edge of one servo and the rising edge of the
 * next are simultaneous.
 *
 * Timing does not depend on the serial traffic: the output compare A interrupt is scheduled
 * MARGIN_TICKS (10 us) before each edge and then waits for the timer to reach the edge before it
 * writes the port. The UART interrupts are short (a few us at most), so whatever the interrupt had
 * to wait for is absorbed by the margin, and every edge lands on its tick plus a constant delay
 * (plus at most the 5 cycles of the polling loop: 0.3 us).
 *
 * Pulse widths are handed over in two buffers: the main loop writes the one the interrupt does
 * not read and then flips `pub` (a one-byte write), so the main loop never disables the timer
 * interrupt to publish. At the start of a frame the interrupt latches the published buffer; the
 * latest pwm_set before a frame start wins.
 */
#include <avr/interrupt.h>
#include <avr/io.h>

#include "protocol_consts.h"
#include "pwm.h"

#define FRAME_TICKS_RAW (F_CPU / TIMER1_PRESCALER / PROTO_PWM_HZ)
#define FRAME_TICKS ((uint16_t)FRAME_TICKS_RAW)
#define NSLOT (N_CHANNELS + 1)
#define IDLE_SLOT_TICKS ((uint16_t)(1500 * TICKS_PER_US))
#define SERVO_MASK ((uint8_t)(((1u << N_CHANNELS) - 1u) << SERVO_FIRST_BIT))
#define MARGIN_TICKS ((uint16_t)(10 * TICKS_PER_US))

#if FRAME_TICKS_RAW < (N_CHANNELS * PULSE_ABS_MAX_US * TICKS_PER_US + 1000)
#error "the pulses of all channels do not fit into one PWM frame"
#endif

struct pwm_set {
    uint16_t ticks[N_CHANNELS];
    uint8_t mask; /* channels that output pulses (bit 0 = servo 1) */
};

static volatile struct pwm_set buf[2];
static volatile uint8_t pub;       /* buffer the interrupt latches */
static volatile uint8_t next_port; /* port value of the next slot, written first thing in the ISR */
static volatile uint8_t slot;      /* slot that starts at the next edge */
static uint16_t edge;              /* timer tick of the next edge, ISR only */
static uint16_t slot_len[NSLOT];   /* ISR only */
static uint8_t slot_port[NSLOT];   /* ISR only */
volatile uint8_t pwm_frames;

static inline uint8_t first_port(uint8_t mask)
{
    return (mask & 1u) ? (uint8_t)(1u << SERVO_FIRST_BIT) : 0u;
}

static inline void latch(const volatile struct pwm_set *b)
{
    uint16_t sum = 0;
    for (uint8_t i = 0; i < N_CHANNELS; i++) {
        uint8_t on = b->mask & (uint8_t)(1u << i);
        slot_len[i] = on ? b->ticks[i] : IDLE_SLOT_TICKS;
        slot_port[i] = on ? (uint8_t)(1u << (SERVO_FIRST_BIT + i)) : 0u;
        sum += slot_len[i];
    }
    slot_len[N_CHANNELS] = FRAME_TICKS - sum;
    slot_port[N_CHANNELS] = 0;
}

ISR(TIMER1_COMPA_vect)
{
    uint8_t port = next_port;
    uint8_t lo = (uint8_t)edge;
    while ((int8_t)(TCNT1L - lo) < 0) /* wait for the edge's tick */
        ;
    PORTD = port; /* the edge */
    uint8_t s = slot;
    if (s == 0) {
        pwm_frames++;
        const volatile struct pwm_set *b = &buf[pub];
        /* next_port was prepared from the buffer published at the start of the gap; if a new
         * buffer switched servo 1 on or off since, it is latched one frame later. */
        if (first_port(b->mask) == port)
            latch(b);
    }
    edge += slot_len[s];
    OCR1A = edge - MARGIN_TICKS;
    s = (s == N_CHANNELS) ? 0 : (uint8_t)(s + 1);
    next_port = (s == 0) ? first_port(buf[pub].mask) : slot_port[s];
    slot = s;
}

void pwm_init(void)
{
    PORTD &= (uint8_t)~SERVO_MASK;
    DDRD |= SERVO_MASK;
    buf[0].mask = 0;
    pub = 0;
    latch(&buf[0]);
    slot = N_CHANNELS; /* start with a short gap */
    slot_len[N_CHANNELS] = 200;
    next_port = 0;
    TCCR1A = 0;
    TCCR1B = (1 << CS11); /* normal mode, clk/8 */
    edge = TCNT1 + 200 + MARGIN_TICKS;
    OCR1A = edge - MARGIN_TICKS;
    TIFR1 = (1 << OCF1A);
    TIMSK1 |= (1 << OCIE1A);
}

void pwm_set(const uint16_t us[N_CHANNELS], uint8_t mask)
{
    uint8_t w = pub ^ 1u;
    const volatile struct pwm_set *cur = &buf[pub];
    volatile struct pwm_set *nxt = &buf[w];
    for (uint8_t i = 0; i < N_CHANNELS; i++)
        nxt->ticks[i] = (mask & (uint8_t)(1u << i)) ? (uint16_t)(us[i] * TICKS_PER_US) : cur->ticks[i];
    nxt->mask = cur->mask | mask;
    pub = w;
}
