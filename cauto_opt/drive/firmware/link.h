/* Controller side of the line protocol of cauto_opt/drive/protocol.py (pure C, no hardware). */
#ifndef LINK_H
#define LINK_H

#include <stdint.h>

#include "config.h"
#include "protocol_consts.h"

enum link_state {
    LINK_IDLE,    /* no handshake since reset */
    LINK_LIMITS,  /* handshake done, waiting for an L line per channel */
    LINK_RUN,     /* limits complete: P lines accepted */
    LINK_STOPPED, /* S received: pulses held, P refused until a new handshake */
    LINK_LOST     /* link watchdog fired: as STOPPED */
};

struct link {
    uint8_t state;
    uint8_t channels;    /* announced in the handshake */
    uint8_t have_limits; /* bit i: L received for servo i + 1 */
    uint8_t pulsed;      /* a P was accepted since the handshake */
    uint16_t expect_seq; /* of the next host line */
    const char *sensors; /* the handshake's <sensors> field (RAM string), e.g. "imu+ina" */
    uint16_t min_us[N_CHANNELS];
    uint16_t max_us[N_CHANNELS];
};

/* Reply buffer size: the longest reply the firmware writes, its "*HH" and the NUL, without the
 * newline (the longest body, "E 65535 RANGE servo4 -65535 us outside 2500 2500", has 48 bytes). */
#define LINK_REPLY_MAX 72

/* Result flags of link_line. */
#define LINK_ACCEPTED 1u /* acknowledged (A): feeds the link watchdog */
#define LINK_PULSES 2u   /* pulses[] holds a command for servos 1..channels */

/* sensors: the handshake's <sensors> field, kept by pointer (NULL: PROTO_SENSORS_NONE). */
void link_init(struct link *k, const char *sensors);

/* One host line without its newline (a trailing CR is ignored). Writes the reply line (with its
 * checksum "*HH", without newline, NUL terminated) to reply and, for an accepted P, the pulses [us]. */
uint8_t link_line(struct link *k, const char *line, uint8_t len, char *reply, uint16_t pulses[N_CHANNELS]);

/* Reply to a line longer than PROTO_MAX_LINE_BYTES, or one that lost bytes (it was not stored). */
void link_too_long(char *reply);

/* The link watchdog fired: a running session stops. Returns 1 if the state changed. */
uint8_t link_timeout(struct link *k);

/* Whether the watchdog applies (a session is open). */
static inline uint8_t link_session_open(const struct link *k)
{
    return k->state == LINK_LIMITS || k->state == LINK_RUN;
}

#endif
