/* Board time and the sampling schedule on Timer1 (pwm.c runs it: normal mode, clk/8).
 *
 * Both interrupts here are shorter than the servo edge's margin (pwm.c: 10 us) and have lower
 * priority than the servo's compare A (vector 11; compare B is 12, overflow 13), so a servo edge
 * never waits for more than one of them. */
#include <avr/interrupt.h>
#include <avr/io.h>

#include "clock.h"
#include "protocol_consts.h"

#define SAMPLE_TICKS ((uint16_t)(F_CPU / TIMER1_PRESCALER / PROTO_SAMPLE_HZ))

#if (F_CPU / TIMER1_PRESCALER / PROTO_SAMPLE_HZ) > 65535
#error "the sample period does not fit Timer1"
#endif

static volatile uint32_t overflows;
volatile uint8_t clock_samples;

ISR(TIMER1_OVF_vect)
{
    overflows++;
}

ISR(TIMER1_COMPB_vect)
{
    OCR1B += SAMPLE_TICKS;
    clock_samples++;
}

void clock_init(void)
{
    OCR1B = TCNT1 + SAMPLE_TICKS;
    TIFR1 = (1 << TOV1) | (1 << OCF1B);
    TIMSK1 |= (1 << TOIE1) | (1 << OCIE1B);
}

uint32_t clock_us(void)
{
    uint32_t o1, o2;
    uint16_t t;
    do { /* an overflow in between: read again (the interrupt runs at once, interrupts are on) */
        o1 = overflows;
        t = TCNT1;
        o2 = overflows;
    } while (o1 != o2);
    return (o1 << 15) + (t >> 1); /* 65536 ticks = 32768 us per overflow */
}

void clock_wait_us(uint16_t us)
{
    uint16_t t0 = TCNT1, n = (uint16_t)(us * TICKS_PER_US);
    while ((uint16_t)(TCNT1 - t0) < n)
        ;
}
