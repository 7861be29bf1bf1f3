/* INA219: big-endian 16-bit registers; the register pointer does not advance, so each register
 * is one pointer write and a 2-byte read. */
#include "ina219.h"
#include "protocol_consts.h"
#include "twi.h"

#define REG_CONFIG 0x00
#define REG_BUS 0x02
#define REG_POWER 0x03
#define REG_CURRENT 0x04
#define REG_CALIBRATION 0x05

static uint8_t write16(uint8_t reg, uint16_t v)
{
    uint8_t b[2] = {(uint8_t)(v >> 8), (uint8_t)v};
    return twi_write(PROTO_INA219_ADDRESS, reg, b, 2);
}

static uint8_t read16(uint8_t reg, uint16_t *v)
{
    uint8_t b[2];
    uint8_t r = twi_read(PROTO_INA219_ADDRESS, reg, b, 2);
    if (r == TWI_OK)
        *v = (uint16_t)(((uint16_t)b[0] << 8) | b[1]);
    return r;
}

uint8_t ina219_init(void)
{
    uint16_t cfg = 0;
    if (write16(REG_CONFIG, PROTO_INA219_CONFIG) != TWI_OK || write16(REG_CALIBRATION, PROTO_INA219_CALIBRATION) != TWI_OK)
        return 0;
    return read16(REG_CONFIG, &cfg) == TWI_OK && cfg == PROTO_INA219_CONFIG;
}

uint8_t ina219_read(uint16_t out[3])
{
    static const uint8_t regs[3] = {REG_BUS, REG_CURRENT, REG_POWER};
    for (uint8_t i = 0; i < 3; i++) {
        uint8_t r = read16(regs[i], &out[i]);
        if (r != TWI_OK)
            return r;
    }
    return TWI_OK;
}
