/* HX711: 24 bits MSB first on PD_SCK rising edges, then one more clock (channel A, gain 128).
 * PD_SCK high for more than 60 us powers the chip down, so a clock's high phase is kept short
 * (1 us plus at most one interrupt: the servo edge's, about 12 us); interrupts stay enabled. */
#include <avr/io.h>

#include "clock.h"
#include "hx711.h"
#include "protocol_consts.h"

#define CELL_MASK ((uint8_t)((1u << LOADCELLS_PROBED) - 1u))

#if LOADCELLS_PROBED > PROTO_LOADCELLS_MAX
#error "LOADCELLS_PROBED exceeds the protocol's load cells"
#endif

void hx711_init(void)
{
    PORTB &= (uint8_t)~CELL_MASK;
    DDRB |= CELL_MASK;             /* PD_SCK low: running */
    DDRC &= (uint8_t)~CELL_MASK;   /* DOUT inputs */
    PORTC |= CELL_MASK;            /* pull-ups: an absent cell reads high (never ready) */
}

uint8_t hx711_ready(void)
{
    return (uint8_t)(~PINC & CELL_MASK);
}

int32_t hx711_read(uint8_t i)
{
    uint8_t sck = (uint8_t)(1u << i), dout = (uint8_t)(1u << i);
    uint32_t v = 0;
    for (uint8_t k = 0; k < 25; k++) {
        PORTB |= sck;
        clock_wait_us(1);
        if (k < 24)
            v = (v << 1) | ((PINC & dout) ? 1u : 0u);
        PORTB &= (uint8_t)~sck;
        clock_wait_us(1);
    }
    if (v & 0x800000UL)
        v |= 0xFF000000UL;
    return (int32_t)v;
}
