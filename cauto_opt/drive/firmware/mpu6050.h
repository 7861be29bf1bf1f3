/* MPU-6050 IMU on I2C (address, WHO_AM_I and configuration: protocol_consts.h). */
#ifndef MPU6050_H
#define MPU6050_H

#include <stdint.h>

/* WHO_AM_I reads PROTO_MPU6050_WHO_AM_I and the configuration was written: 1, else 0. */
uint8_t mpu6050_init(void);

/* ACCEL_X/Y/Z and GYRO_X/Y/Z counts (one burst read from ACCEL_XOUT_H); a twi_result. */
uint8_t mpu6050_read(int16_t out[6]);

#endif
