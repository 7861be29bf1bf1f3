/* The sensors of protocol version 3: found at boot, sampled at PROTO_SAMPLE_HZ into D lines. */
#ifndef SENSE_H
#define SENSE_H

#include <stdint.h>

/* D line buffer: the longest line ("D" + 13 fields + 4 load cells, 88 bytes), "*HH" and NUL. */
#define SENSE_LINE_MAX 96

/* Look for the sensors (load cells: up to LOADCELL_DETECT_MS; IMU, INA219 over I2C, bounded).
 * After pwm_init, clock_init and sei. */
void sense_init(void);

/* The handshake's <sensors> field ("none", "imu+ina+lc4", ...). */
const char *sense_token(void);

/* Whether any sensor was found (then a session sends D lines). */
uint8_t sense_any(void);

/* A new session: the sample counter restarts at 0. */
void sense_restart(void);

/* n sample ticks passed without a sample (the main loop was late): the counter skips them. */
void sense_skip(uint8_t n);

/* Take the sample due at the sample tick (the counter advances) and write its D line (with its
 * checksum, without newline, NUL terminated) to line. */
void sense_sample(char line[SENSE_LINE_MAX]);

/* Poll the load cells between samples (reads the ones with a conversion ready). */
void sense_poll_loadcells(void);

#endif
