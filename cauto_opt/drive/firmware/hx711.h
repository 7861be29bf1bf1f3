/* HX711 load cell ADCs, bit-banged: cell i (0-based) PD_SCK on PB<i>, DOUT on PC<i> (config.h). */
#ifndef HX711_H
#define HX711_H

#include <stdint.h>

#include "config.h"

void hx711_init(void);

/* Bit i set: DOUT of cell i is low (a conversion is ready). */
uint8_t hx711_ready(void);

/* Clock out the 24-bit conversion of cell i (ready) and select channel A, gain 128 for the next
 * one (25 clocks); the signed count. */
int32_t hx711_read(uint8_t i);

#endif
