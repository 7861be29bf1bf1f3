/* I2C master, polled. The main loop calls it; the servo timer's interrupt (and the UART's) keep
 * running during a transfer, so a transfer never delays a servo edge. Every wait for TWINT (and
 * for the stop condition) ends after TWI_TIMEOUT_US: then the TWI is switched off (which releases
 * SDA and SCL), the bus is cleared (clear_bus) and the TWI switched on again, and the transfer
 * reports TWI_TIMEOUT.
 *
 * Status codes per the ATmega328P datasheet (22.7). After SLA+W the hardware answers 0x18 / 0x20;
 * simavr 1.6 answers 0x28 / 0x30 there, which are accepted as the same (they cannot occur on the
 * hardware at that point). */
#include <avr/io.h>

#include "clock.h"
#include "config.h"
#include "twi.h"

#define TW_START 0x08
#define TW_REP_START 0x10
#define TW_MT_SLA_ACK 0x18
#define TW_MT_SLA_NACK 0x20
#define TW_MT_DATA_ACK 0x28
#define TW_MT_DATA_NACK 0x30
#define TW_MR_SLA_ACK 0x40
#define TW_MR_SLA_NACK 0x48
#define TW_MR_DATA_ACK 0x50
#define TW_MR_DATA_NACK 0x58

#define TIMEOUT_TICKS ((uint16_t)(TWI_TIMEOUT_US * TICKS_PER_US))
#define TWBR_VALUE ((F_CPU / TWI_HZ - 16UL) / 2UL)

#if TWBR_VALUE > 255 || TWBR_VALUE < 1
#error "TWI_HZ out of range for prescaler 1"
#endif

uint8_t twi_timeouts;

#define SDA (1 << PC4)
#define SCL (1 << PC5)

/* With the TWI off: a device left in the middle of a read (the board was reset during a transfer)
 * holds SDA low until it has clocked out its byte. Up to nine SCL pulses (open drain: pulled low
 * or released to the pull-up, 5 us each phase) let it finish, then a STOP frees the bus (the
 * usual I2C bus clear; at most about 100 us). */
static void clear_bus(void)
{
    TWCR = 0;
    DDRC &= (uint8_t)~(SDA | SCL);
    PORTC |= SDA | SCL;
    for (uint8_t i = 0; i < 9 && !(PINC & SDA); i++) {
        PORTC &= (uint8_t)~SCL;
        DDRC |= SCL;
        clock_wait_us(5);
        DDRC &= (uint8_t)~SCL;
        PORTC |= SCL;
        clock_wait_us(5);
    }
    PORTC &= (uint8_t)~SDA; /* STOP: SDA low, then released while SCL is high */
    DDRC |= SDA;
    clock_wait_us(5);
    DDRC &= (uint8_t)~SDA;
    PORTC |= SDA;
    clock_wait_us(5);
}

void twi_init(void)
{
    clear_bus();                      /* leaves the internal pull-ups on, besides the modules' */
    TWSR = 0;                         /* prescaler 1 */
    TWBR = (uint8_t)TWBR_VALUE;
    TWCR = (1 << TWEN);
}

static uint8_t reset_bus(void)
{
    clear_bus(); /* the TWI off releases SDA and SCL; then the bus clear */
    TWCR = (1 << TWEN);
    twi_timeouts++;
    return TWI_TIMEOUT;
}

/* Start the action in cr and wait for TWINT; 0xFF on a timeout, else the status. */
static uint8_t step(uint8_t cr)
{
    TWCR = (uint8_t)(cr | (1 << TWINT) | (1 << TWEN));
    uint16_t t0 = clock_ticks();
    while (!(TWCR & (1 << TWINT))) {
        if ((uint16_t)(clock_ticks() - t0) > TIMEOUT_TICKS)
            return 0xFF;
    }
    return (uint8_t)(TWSR & 0xF8);
}

static uint8_t stop(void)
{
    TWCR = (1 << TWINT) | (1 << TWEN) | (1 << TWSTO);
    uint16_t t0 = clock_ticks();
    while (TWCR & (1 << TWSTO)) {
        if ((uint16_t)(clock_ticks() - t0) > TIMEOUT_TICKS)
            return reset_bus();
    }
    return TWI_OK;
}

static uint8_t fail(uint8_t st)
{
    if (st == 0xFF)
        return reset_bus();
    stop();
    return (st == TW_MT_SLA_NACK || st == TW_MR_SLA_NACK || st == TW_MT_DATA_NACK) ? TWI_NACK : TWI_ERROR;
}

/* START (or repeated START) and SLA+W: TWI_OK or the failure, the bus stopped after a failure. */
static uint8_t begin(uint8_t addr, uint8_t rw)
{
    uint8_t st = step(1 << TWSTA);
    if (st != TW_START && st != TW_REP_START)
        return fail(st);
    TWDR = (uint8_t)((addr << 1) | rw);
    st = step(0);
    if (rw) {
        if (st != TW_MR_SLA_ACK)
            return fail(st);
    } else if (st != TW_MT_SLA_ACK && st != TW_MT_DATA_ACK) {
        return fail(st == TW_MT_DATA_NACK ? TW_MT_SLA_NACK : st);
    }
    return TWI_OK;
}

static uint8_t send(uint8_t b)
{
    TWDR = b;
    uint8_t st = step(0);
    return st == TW_MT_DATA_ACK ? TWI_OK : fail(st);
}

uint8_t twi_write(uint8_t addr, uint8_t reg, const uint8_t *data, uint8_t n)
{
    uint8_t r = begin(addr, 0);
    if (r == TWI_OK)
        r = send(reg);
    for (uint8_t i = 0; r == TWI_OK && i < n; i++)
        r = send(data[i]);
    return r == TWI_OK ? stop() : r;
}

uint8_t twi_read(uint8_t addr, uint8_t reg, uint8_t *data, uint8_t n)
{
    uint8_t r = begin(addr, 0);
    if (r == TWI_OK)
        r = send(reg);
    if (r == TWI_OK)
        r = begin(addr, 1); /* repeated start */
    for (uint8_t i = 0; r == TWI_OK && i < n; i++) {
        uint8_t last = i + 1u == n;
        uint8_t st = step(last ? 0 : (1 << TWEA));
        if (st != (last ? TW_MR_DATA_NACK : TW_MR_DATA_ACK))
            return fail(st);
        data[i] = TWDR;
    }
    return r == TWI_OK ? stop() : r;
}
