/* I2C master on the ATmega328P's TWI, polled (no TWI interrupt), every wait bounded. */
#ifndef TWI_H
#define TWI_H

#include <stdint.h>

enum twi_result {
    TWI_OK = 0,
    TWI_NACK,    /* the device did not acknowledge (absent, busy) */
    TWI_TIMEOUT, /* the bus did not move within TWI_TIMEOUT_US (stuck low, clock stretched): TWI reset */
    TWI_ERROR    /* arbitration lost, bus error, unexpected status */
};

void twi_init(void);

/* Write n bytes to register reg of the 7-bit address addr. */
uint8_t twi_write(uint8_t addr, uint8_t reg, const uint8_t *data, uint8_t n);

/* Read n (>= 1) bytes from register reg on (register pointer, repeated start, read). */
uint8_t twi_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t n);

/* Transfers that timed out since boot (wraps). */
extern uint8_t twi_timeouts;

#endif
