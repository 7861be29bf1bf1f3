/* Board time and the sampling schedule, from Timer1 (free running, 0.5 us per tick, see pwm.c). */
#ifndef CLOCK_H
#define CLOCK_H

#include <stdint.h>

#include "config.h"

/* Incremented by the Timer1 compare B interrupt every 1/PROTO_SAMPLE_HZ s (wraps). */
extern volatile uint8_t clock_samples;

/* After pwm_init: the overflow interrupt (board time) and compare B (the sample ticks). */
void clock_init(void);

/* Board time [us] since reset, mod 2^32. Main loop only (interrupts enabled). */
uint32_t clock_us(void);

/* Timer1 ticks now (0.5 us), for short bounded waits. */
static inline uint16_t clock_ticks(void);

#include <avr/io.h>
static inline uint16_t clock_ticks(void)
{
    return TCNT1;
}

/* Busy wait of at least us microseconds (us < 32000; interrupts keep running). */
void clock_wait_us(uint16_t us);

#endif
