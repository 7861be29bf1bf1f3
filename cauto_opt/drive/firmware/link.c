/* Line protocol, controller side: see cauto_opt/drive/protocol.py for the specification.
 *
 * Checks, in order: framing and checksum (CHECKSUM), a readable sequence number (PARSE), the
 * sequence (SEQ: H must carry 0, every other line of a session the previous one + 1 mod 65536),
 * kind and fields (PARSE), state (STATE), then values (VERSION, RANGE). A refused line changes nothing but the expected sequence number:
 * every line with a valid checksum consumes its number (the next line must carry it + 1, as the
 * host counts), and so does a damaged line that still carries the expected number (so the host's
 * S after the error is accepted). The error reply carries the line's sequence number as far as it
 * can be read, or -1. Every reply is sealed like a host line: "<body>*HH", the XOR of the body's
 * bytes in two upper-case hex digits (seal).
 */
#include "link.h"

#ifdef __AVR__
#include <avr/pgmspace.h> /* the reply texts stay in flash */
#else
#define PSTR(s) (s)
#define pgm_read_byte(p) (*(const char *)(p))
#endif

#define MAX_FIELDS 8
#define STR_(x) #x
#define STR(x) STR_(x)

/* s: a string in program memory (PSTR) */
static char *put_str(char *p, const char *s)
{
    char c;
    while ((c = (char)pgm_read_byte(s++)) != 0)
        *p++ = c;
    return p;
}

static char *put_uint(char *p, uint16_t v)
{
    char tmp[5];
    uint8_t n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n)
        *p++ = tmp[--n];
    return p;
}

static char *put_int(char *p, int32_t v)
{
    if (v < 0) {
        *p++ = '-';
        v = -v;
    }
    if (v > 65535)
        return put_str(p, PSTR("big"));
    return put_uint(p, (uint16_t)v);
}

static char *begin_error(char *reply, int32_t seq, const char *code)
{
    char *p = reply;
    *p++ = PROTO_KIND_ERROR;
    *p++ = ' ';
    p = put_int(p, seq);
    *p++ = ' ';
    p = put_str(p, code);
    *p++ = ' ';
    return p;
}

static uint8_t error(char *reply, int32_t seq, const char *code, const char *text)
{
    char *p = begin_error(reply, seq, code);
    p = put_str(p, text);
    *p = 0;
    return 0;
}

static uint8_t ack(char *reply, uint16_t seq)
{
    char *p = reply;
    *p++ = PROTO_KIND_ACK;
    *p++ = ' ';
    p = put_uint(p, seq);
    *p = 0;
    return LINK_ACCEPTED;
}

static char hex_char(uint8_t v)
{
    return (char)(v < 10u ? '0' + v : 'A' - 10 + v);
}

/* Append "*HH" (the XOR of every byte before it) to the NUL-terminated reply. */
static void seal(char *reply)
{
    uint8_t x = 0;
    char *p = reply;
    while (*p)
        x ^= (uint8_t)*p++;
    *p++ = PROTO_CHECKSUM_MARK;
    *p++ = hex_char((uint8_t)(x >> 4));
    *p++ = hex_char((uint8_t)(x & 0x0Fu));
    *p = 0;
}

static int8_t hex_digit(char c)
{
    if (c >= '0' && c <= '9')
        return (int8_t)(c - '0');
    if (c >= 'A' && c <= 'F') /* upper case only, as protocol.py writes it */
        return (int8_t)(c - 'A' + 10);
    return -1;
}

/* Unsigned decimal field [s, e) without leading zeros beyond "0"; -1 if malformed or > 65535. */
static int32_t parse_seq(const char *s, const char *e)
{
    if (s >= e || e - s > 5 || (*s == '0' && e - s > 1))
        return -1;
    int32_t v = 0;
    for (; s < e; s++) {
        if (*s < '0' || *s > '9')
            return -1;
        v = v * 10 + (*s - '0');
    }
    return v < (int32_t)PROTO_SEQ_MODULUS ? v : -1;
}

/* Signed decimal field [s, e) of at most 6 digits into *out; 0 if malformed. */
static uint8_t parse_int(const char *s, const char *e, int32_t *out)
{
    uint8_t neg = 0;
    if (s < e && *s == '-') {
        neg = 1;
        s++;
    }
    if (s >= e || e - s > 6)
        return 0;
    int32_t v = 0;
    for (; s < e; s++) {
        if (*s < '0' || *s > '9')
            return 0;
        v = v * 10 + (*s - '0');
    }
    *out = neg ? -v : v;
    return 1;
}

/* Sequence number of a line as far as it can be read without trusting the checksum. */
static int32_t readable_seq(const char *line, uint8_t len)
{
    if (len < 3 || line[1] != ' ')
        return PROTO_SEQ_UNREADABLE;
    const char *s = line + 2, *e = s, *end = line + len;
    while (e < end && *e != ' ' && *e != PROTO_CHECKSUM_MARK)
        e++;
    if (e >= end)
        return PROTO_SEQ_UNREADABLE;
    return parse_seq(s, e);
}

void link_init(struct link *k, const char *sensors)
{
    k->sensors = sensors;
    k->state = LINK_IDLE;
    k->channels = 0;
    k->have_limits = 0;
    k->pulsed = 0;
    k->expect_seq = 0;
}

void link_too_long(char *reply)
{
    error(reply, PROTO_SEQ_UNREADABLE, PSTR(PROTO_ERR_PARSE), PSTR("line too long or bytes lost"));
    seal(reply);
}

uint8_t link_timeout(struct link *k)
{
    if (!link_session_open(k))
        return 0;
    k->state = LINK_LOST;
    return 1;
}

static uint8_t refuse_state(struct link *k, char *reply, uint16_t seq)
{
    const char *why;
    switch (k->state) {
    case LINK_IDLE:
        why = PSTR("no handshake");
        break;
    case LINK_LIMITS:
        why = PSTR("limits missing");
        break;
    case LINK_STOPPED:
        why = PSTR("stopped, handshake first");
        break;
    case LINK_LOST:
        why = PSTR("link lost, handshake first");
        break;
    default:
        why = PSTR("not now");
        break;
    }
    return error(reply, seq, PSTR(PROTO_ERR_STATE), why);
}

/* link_line without the seal on the reply */
static uint8_t answer(struct link *k, const char *line, uint8_t len, char *reply, uint16_t pulses[N_CHANNELS])
{
    if (len && line[len - 1] == '\r')
        len--;
    int32_t rseq = readable_seq(line, len);

    /* framing "<body>*HH" and the XOR checksum of the body */
    uint8_t framed = len >= 3 + PROTO_CHECKSUM_DIGITS && line[len - 1 - PROTO_CHECKSUM_DIGITS] == PROTO_CHECKSUM_MARK;
    uint8_t body = framed ? (uint8_t)(len - 1 - PROTO_CHECKSUM_DIGITS) : 0;
    if (framed) {
        uint8_t x = 0;
        for (uint8_t i = 0; i < body; i++)
            x ^= (uint8_t)line[i];
        int8_t hi = hex_digit(line[body + 1]), lo = hex_digit(line[body + 2]);
        framed = hi >= 0 && lo >= 0 && (uint8_t)((hi << 4) | lo) == x;
    }
    if (!framed) {
        /* a damaged line that still carries the expected number used it up on the host */
        if (rseq >= 0 && (uint16_t)rseq == k->expect_seq)
            k->expect_seq = (uint16_t)(rseq + 1);
        return error(reply, rseq, PSTR(PROTO_ERR_CHECKSUM), PSTR("bad checksum"));
    }

    /* "K <seq>[ <int>]*": the sequence number first, every readable one is used up */
    if (rseq < 0)
        return error(reply, PROTO_SEQ_UNREADABLE, PSTR(PROTO_ERR_PARSE), PSTR("bad sequence number"));
    uint16_t seq = (uint16_t)rseq;
    char kind = line[0];
    uint16_t expected = k->expect_seq;
    k->expect_seq = (uint16_t)(seq + 1u);
    if (kind == PROTO_KIND_HANDSHAKE) {
        if (seq != 0)
            return error(reply, seq, PSTR(PROTO_ERR_SEQ), PSTR("handshake must carry 0"));
    } else if (k->state != LINK_IDLE && seq != expected) {
        char *q = begin_error(reply, seq, PSTR(PROTO_ERR_SEQ));
        q = put_str(q, PSTR("expected "));
        q = put_uint(q, expected);
        *q = 0;
        return 0;
    }
    int32_t f[MAX_FIELDS];
    uint8_t nf = 0;
    const char *p = line + 2, *end = line + body;
    while (p < end && *p != ' ')
        p++; /* skip the sequence number */
    while (p < end) {
        const char *s = ++p; /* past the single space */
        while (p < end && *p != ' ')
            p++;
        if (nf == MAX_FIELDS || !parse_int(s, p, &f[nf]))
            return error(reply, seq, PSTR(PROTO_ERR_PARSE), PSTR("bad field"));
        nf++;
    }
    uint8_t want;
    switch (kind) {
    case PROTO_KIND_HANDSHAKE:
    case PROTO_KIND_LIMITS:
        want = 3;
        break;
    case PROTO_KIND_PULSES:
        want = k->state == LINK_RUN ? k->channels : nf;
        break;
    case PROTO_KIND_STOP:
        want = 0;
        break;
    default:
        return error(reply, seq, PSTR(PROTO_ERR_PARSE), PSTR("unknown line kind"));
    }
    if (nf != want)
        return error(reply, seq, PSTR(PROTO_ERR_PARSE), PSTR("wrong number of fields"));

    switch (kind) {
    case PROTO_KIND_HANDSHAKE: {
        if (f[0] != PROTO_VERSION)
            return error(reply, seq, PSTR(PROTO_ERR_VERSION), PSTR("board speaks version " STR(PROTO_VERSION)));
        if (f[1] < 1 || f[1] > N_CHANNELS)
            return error(reply, seq, PSTR(PROTO_ERR_RANGE), PSTR("board has " STR(N_CHANNELS) " channels"));
        if (f[2] != PROTO_PWM_HZ)
            return error(reply, seq, PSTR(PROTO_ERR_RANGE), PSTR("board runs " STR(PROTO_PWM_HZ) " Hz PWM only"));
        k->state = LINK_LIMITS;
        k->channels = (uint8_t)f[1];
        k->have_limits = 0;
        k->pulsed = 0;
        char *q = reply;
        *q++ = PROTO_KIND_ACK;
        *q++ = ' ';
        q = put_uint(q, seq);
        *q++ = ' ';
        q = put_uint(q, PROTO_VERSION);
        *q++ = ' ';
        q = put_uint(q, k->channels);
        *q++ = ' ';
        if (k->sensors) {
            for (const char *s = k->sensors; *s;)
                *q++ = *s++;
        } else {
            q = put_str(q, PSTR(PROTO_SENSORS_NONE));
        }
        *q = 0;
        return LINK_ACCEPTED;
    }
    case PROTO_KIND_LIMITS: {
        if (!(k->state == LINK_LIMITS || (k->state == LINK_RUN && !k->pulsed)))
            return k->state == LINK_RUN ? error(reply, seq, PSTR(PROTO_ERR_STATE), PSTR("limits after pulses"))
                                        : refuse_state(k, reply, seq);
        if (f[0] < 1 || f[0] > k->channels)
            return error(reply, seq, PSTR(PROTO_ERR_RANGE), PSTR("no such channel"));
        if (f[1] < PULSE_ABS_MIN_US || f[2] > PULSE_ABS_MAX_US || f[1] > f[2])
            return error(reply, seq, PSTR(PROTO_ERR_RANGE), PSTR("limits outside " STR(PULSE_ABS_MIN_US) ".." STR(PULSE_ABS_MAX_US) " us"));
        uint8_t i = (uint8_t)(f[0] - 1);
        k->min_us[i] = (uint16_t)f[1];
        k->max_us[i] = (uint16_t)f[2];
        k->have_limits |= (uint8_t)(1u << i);
        if (k->have_limits == (uint8_t)((1u << k->channels) - 1u))
            k->state = LINK_RUN;
        return ack(reply, seq);
    }
    case PROTO_KIND_PULSES: {
        if (k->state != LINK_RUN)
            return refuse_state(k, reply, seq);
        for (uint8_t i = 0; i < k->channels; i++) {
            if (f[i] < (int32_t)k->min_us[i] || f[i] > (int32_t)k->max_us[i]) {
                char *q = begin_error(reply, seq, PSTR(PROTO_ERR_RANGE));
                q = put_str(q, PSTR("servo"));
                q = put_uint(q, (uint16_t)(i + 1u));
                *q++ = ' ';
                q = put_int(q, f[i]);
                q = put_str(q, PSTR(" us outside "));
                q = put_uint(q, k->min_us[i]);
                *q++ = ' ';
                q = put_uint(q, k->max_us[i]);
                *q = 0;
                return 0;
            }
        }
        for (uint8_t i = 0; i < k->channels; i++)
            pulses[i] = (uint16_t)f[i];
        k->pulsed = 1;
        return (uint8_t)(ack(reply, seq) | LINK_PULSES);
    }
    default: /* PROTO_KIND_STOP */
        if (k->state != LINK_IDLE)
            k->state = LINK_STOPPED;
        return ack(reply, seq);
    }
}

uint8_t link_line(struct link *k, const char *line, uint8_t len, char *reply, uint16_t pulses[N_CHANNELS])
{
    uint8_t r = answer(k, line, len, reply, pulses);
    seal(reply);
    return r;
}
