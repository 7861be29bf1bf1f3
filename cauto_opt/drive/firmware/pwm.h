/* Four servo pulses per 50 Hz frame from Timer1 (see pwm.c). */
#ifndef PWM_H
#define PWM_H

#include <stdint.h>

#include "config.h"

/* Incremented by the timer interrupt at the start of every PWM frame (wraps). */
extern volatile uint8_t pwm_frames;

void pwm_init(void);

/* Pulse widths [us] of the channels whose bit is set in mask (bit 0 = servo 1); the other
 * channels keep what they had. Takes effect at the start of the next PWM frame. Main loop only. */
void pwm_set(const uint16_t us[N_CHANNELS], uint8_t mask);

#endif
