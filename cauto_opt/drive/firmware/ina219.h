/* INA219 monitor of the servo supply on I2C (address, configuration, calibration: protocol_consts.h). */
#ifndef INA219_H
#define INA219_H

#include <stdint.h>

/* Configuration and calibration written and the configuration reads back: 1, else 0. */
uint8_t ina219_init(void);

/* Raw bus voltage (0x02), current (0x04) and power (0x03) registers; a twi_result. */
uint8_t ina219_read(uint16_t out[3]);

#endif
