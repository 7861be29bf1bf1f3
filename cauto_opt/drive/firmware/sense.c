/* Sensor sampling: what was found at boot, one sample per tick of clock.c, the D line.
 *
 * A sample: board time, then the IMU burst (14 bytes), then the INA219's three registers, then
 * the latest load cell conversions. A device whose transfer fails this time gets '-' fields (a
 * stuck bus costs at most TWI_TIMEOUT_US per device and sample; after a timeout the other I2C
 * device is skipped for this sample). */
#include <avr/io.h>
#include <avr/wdt.h>

#include "clock.h"
#include "config.h"
#include "hx711.h"
#include "ina219.h"
#include "mpu6050.h"
#include "protocol_consts.h"
#include "sense.h"
#include "twi.h"

#define SILENT_SAMPLES ((uint16_t)(LOADCELL_SILENT_MS * PROTO_SAMPLE_HZ / 1000u))

static uint8_t have_imu, have_ina, n_cells;
static char token[16];
static uint16_t counter;
static int32_t cell_value[PROTO_LOADCELLS_MAX];
static uint16_t cell_age[PROTO_LOADCELLS_MAX]; /* samples since the cell's last conversion */

static char *put_s(char *p, const char *s)
{
    while (*s)
        *p++ = *s++;
    return p;
}

void sense_init(void)
{
    hx711_init();
    twi_init();
#if LOADCELLS_PROBED > 0
    uint8_t seen = 0;
    {
        uint32_t t0 = clock_us();
        while ((uint32_t)(clock_us() - t0) < LOADCELL_DETECT_MS * 1000UL && seen != (uint8_t)((1u << LOADCELLS_PROBED) - 1u)) {
            uint8_t r = hx711_ready();
            for (uint8_t i = 0; i < LOADCELLS_PROBED; i++) {
                if (r & (1u << i)) {
                    cell_value[i] = hx711_read(i);
                    seen |= (uint8_t)(1u << i);
                }
            }
            wdt_reset();
        }
    }
#endif
#if LOADCELLS_PROBED > 0
    while (n_cells < LOADCELLS_PROBED && (seen & (1u << n_cells)))
        n_cells++;
#endif
    while (clock_us() < IMU_STARTUP_MS * 1000UL)
        ;
    have_imu = mpu6050_init();
    have_ina = ina219_init();
    char *p = token;
    if (have_imu)
        p = put_s(p, "imu+");
    if (have_ina)
        p = put_s(p, "ina+");
    if (n_cells) {
        p = put_s(p, "lc");
        *p++ = (char)('0' + n_cells);
        *p++ = '+';
    }
    if (p == token)
        p = put_s(p, PROTO_SENSORS_NONE) + 1;
    p[-1] = 0; /* drops the last '+' (or after "none") */
}

const char *sense_token(void)
{
    return token;
}

uint8_t sense_any(void)
{
    return have_imu || have_ina || n_cells;
}

void sense_restart(void)
{
    counter = 0;
}

void sense_skip(uint8_t n)
{
    counter = (uint16_t)(counter + n);
}

void sense_poll_loadcells(void)
{
    uint8_t r = hx711_ready();
    for (uint8_t i = 0; i < n_cells; i++) {
        if (r & (1u << i)) {
            cell_value[i] = hx711_read(i);
            cell_age[i] = 0;
        }
    }
}

static char hex(uint8_t v)
{
    v &= 0x0Fu;
    return (char)(v < 10u ? '0' + v : 'A' - 10 + v);
}

/* " " and the low 4 * digits bits of v in upper-case hex */
static char *put_hex(char *p, uint32_t v, uint8_t digits)
{
    *p++ = ' ';
    for (int8_t k = (int8_t)(digits - 1); k >= 0; k--)
        *p++ = hex((uint8_t)(v >> (4 * k)));
    return p;
}

static char *put_dashes(char *p, uint8_t n)
{
    while (n--) {
        *p++ = ' ';
        *p++ = '-';
    }
    return p;
}

void sense_sample(char line[SENSE_LINE_MAX])
{
    uint32_t t = clock_us();
    uint16_t n = counter++;
    int16_t imu[6];
    uint16_t ina[3];
    uint8_t imu_ok = 0, ina_ok = 0;
    uint8_t stuck = 0;
    if (have_imu) {
        uint8_t r = mpu6050_read(imu);
        imu_ok = r == TWI_OK;
        stuck = r == TWI_TIMEOUT; /* the bus timed out: no second wait for it in this sample */
    }
    if (have_ina && !stuck)
        ina_ok = ina219_read(ina) == TWI_OK;
    sense_poll_loadcells();

    char *p = line;
    *p++ = PROTO_KIND_SAMPLE;
    p = put_hex(p, n, 4);
    p = put_hex(p, t, 8);
    if (imu_ok) {
        for (uint8_t i = 0; i < 6; i++)
            p = put_hex(p, (uint16_t)imu[i], 4);
    } else {
        p = put_dashes(p, 6);
    }
    if (ina_ok) {
        for (uint8_t i = 0; i < 3; i++)
            p = put_hex(p, ina[i], 4);
    } else {
        p = put_dashes(p, 3);
    }
    for (uint8_t i = 0; i < n_cells; i++) {
        if (cell_age[i] < SILENT_SAMPLES) {
            p = put_hex(p, (uint32_t)cell_value[i], 6);
            cell_age[i]++;
        } else {
            p = put_dashes(p, 1);
        }
    }
    uint8_t x = 0;
    for (char *q = line; q < p; q++)
        x ^= (uint8_t)*q;
    *p++ = PROTO_CHECKSUM_MARK;
    *p++ = hex((uint8_t)(x >> 4));
    *p++ = hex(x);
    *p = 0;
}
