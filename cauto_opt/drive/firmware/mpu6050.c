/* MPU-6050: wake it up, set the full scales the host converts with (protocol_consts.h:
 * +-2 g, +-250 deg/s, DLPF, 200 Hz), read accelerometer, temperature and gyro in one 14-byte
 * burst from ACCEL_XOUT_H (big-endian int16 each; the temperature is skipped). */
#include "mpu6050.h"
#include "protocol_consts.h"
#include "twi.h"

static const uint8_t init_regs[] = PROTO_MPU6050_INIT;

uint8_t mpu6050_init(void)
{
    uint8_t who = 0;
    if (twi_read(PROTO_MPU6050_ADDRESS, PROTO_MPU6050_WHO_AM_I_REG, &who, 1) != TWI_OK || who != PROTO_MPU6050_WHO_AM_I)
        return 0;
    for (uint8_t i = 0; i < sizeof init_regs; i += 2) {
        if (twi_write(PROTO_MPU6050_ADDRESS, init_regs[i], &init_regs[i + 1], 1) != TWI_OK)
            return 0;
    }
    return 1;
}

uint8_t mpu6050_read(int16_t out[6])
{
    uint8_t b[14];
    uint8_t r = twi_read(PROTO_MPU6050_ADDRESS, PROTO_MPU6050_ACCEL_XOUT_H, b, sizeof b);
    if (r != TWI_OK)
        return r;
    for (uint8_t i = 0; i < 3; i++) {
        out[i] = (int16_t)(((uint16_t)b[2 * i] << 8) | b[2 * i + 1]);
        out[3 + i] = (int16_t)(((uint16_t)b[8 + 2 * i] << 8) | b[8 + 2 * i + 1]);
    }
    return TWI_OK;
}
