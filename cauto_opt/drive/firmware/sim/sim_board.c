/* Hardware-in-the-loop harness: the servo board firmware (.hex) on a simulated ATmega328P
 * (libsimavr), its UART bridged to a pseudo-terminal, its pins traced with cycle timestamps.
 *
 *   sim_board FIRMWARE.hex LOG [--speed F] [--duration-s S] [DEVICES] [--cosim]
 *
 * DEVICES (none by default: a servo-only board):
 *   --imu                      an MPU-6050 at I2C 0x68 (register model below)
 *   --ina                      an INA219 at I2C 0x40
 *   --loadcells N              N HX711 load cells on PB0..PB(N-1) (PD_SCK) / PC0..PC(N-1) (DOUT)
 *   --lc-sps R                 their conversion rate (80, or 10) [1/s]
 *   --imu-raw AX,AY,AZ,GX,GY,GZ  the IMU's ACCEL/GYRO registers (signed counts)
 *   --ina-raw BUS,CUR,PWR      the INA219's bus voltage, current and power registers (raw 16 bits;
 *                              current and power read 0 until the calibration register is written)
 *   --lc-raw C1,C2,...         the load cells' conversions (signed 24-bit counts)
 *   --stuck-bus                SDA held low: no START condition ever completes (TWINT never rises)
 *
 * --cosim: no pty and no pacing; the simulation runs in lockstep with commands on stdin and its
 * events on stdout (docs/protocol.md, "Co-simulation harness"):
 *   in:  SET IMU ax ay az gx gy gz | SET INA bus cur pwr | SET LC c1 .. cN | SET LCSPS r |
 *        SET STUCK 0|1 |
 *        RX <text> | STEP <us> | RESET | QUIT
 *   out: READY <cycle> once; per STEP: PIN <cycle> <name> <0|1>, TX <cycle> <text>, then DONE <cycle>
 *
 * Prints "PTY /dev/pts/N" on stdout once the board has run 10 ms (its UART is set up); the host
 * opens that device as its serial port. The simulation is paced to F x real time (default 1) so the host's timeouts and the
 * firmware's watchdog see the same clock. SIGUSR1 resets the AVR (the reset button / DTR pulse of
 * an Arduino); SIGTERM or SIGINT ends the run.
 *
 * LOG has one event per line, times in CPU cycles at 16 MHz since the start (resets included):
 *   <cycle> PIN <D4|D5|D6|D7|D13|SCL> <0|1> output level of a servo pin, the LED or SCL (A5, as
 *                                          GPIO: the firmware's I2C bus clear)
 *   <cycle> RX <first_cycle> <text>        host line pushed into the UART (cycle of its newline);
 *                                          bytes outside printable ASCII and backslash as \xHH
 *   <cycle> TX <first_cycle> <text>        line written by the firmware (cycle of its newline)
 *   <cycle> RESET                          AVR reset (every output drops: pins become inputs)
 *   <cycle> HX711 <i> POWERDOWN            load cell i's PD_SCK stayed high > 60 us (the chip
 *                                          would power down: a firmware timing fault)
 *   <cycle> END
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_ioport.h>
#include <simavr/avr_twi.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_hex.h>
#include <simavr/sim_interrupts.h>
#include <simavr/sim_io.h>
#include <simavr/sim_irq.h>

#define FREQ 16000000UL
#define LINE_MAX_LOG 512
#define SLICE 1600 /* cycles: 100 us */

static avr_t *avr;
static FILE *logf;
static uint64_t cycle_base; /* cycles before the last reset */
static int master_fd = -1;
static volatile sig_atomic_t want_reset, want_stop;
static int uart_xoff;

struct pin {
    char port;
    int bit;
    const char *name;
    int level;
    int log_only; /* not among the co-simulation's PIN events */
};
static struct pin pins[] = {
    {'D', 4, "D4", 0, 0}, {'D', 5, "D5", 0, 0}, {'D', 6, "D6", 0, 0}, {'D', 7, "D7", 0, 0}, {'B', 5, "D13", 0, 0},
    {'C', 5, "SCL", 1, 1}, /* driven low by the firmware's bus clear (the TWI itself is not modelled at pin level) */
};
#define NPINS (sizeof pins / sizeof pins[0])

static uint64_t now_cycle(void) { return cycle_base + avr->cycle; }

/* ------------------------------------------------------------------ I2C devices
 * Register-level models answering simavr's TWI messages (avr_twi.h): a START carries the address
 * byte (7-bit address << 1 | R/W); the addressed device acknowledges at once (TWI_COND_ACK), takes
 * the written bytes (the first one of a write is the register pointer) and answers each read
 * request with the next byte (TWI_COND_READ). An absent device does not answer: NACK. */
#define NLC_MAX 4
#define MPU_ADDR 0x68
#define INA_ADDR 0x40

struct i2c_dev {
    uint8_t addr;
    int present;
    int (*write)(struct i2c_dev *d, uint8_t b, int first);
    uint8_t (*read)(struct i2c_dev *d);
    uint8_t ptr;
    int byte_index; /* of a read of the INA219's 16-bit register */
};

static uint8_t mpu_regs[128];
static uint16_t ina_regs[6];
static int16_t imu_raw[6];
static uint16_t ina_raw[3];
static int stuck_bus;
static avr_irq_t *twi_in;
static avr_twi_t *twi;
static struct i2c_dev *selected;

static void mpu_reset(void)
{
    memset(mpu_regs, 0, sizeof mpu_regs);
    mpu_regs[0x75] = 0x68; /* WHO_AM_I */
    mpu_regs[0x6B] = 0x40; /* PWR_MGMT_1: asleep after power-up */
}

static int mpu_write(struct i2c_dev *d, uint8_t b, int first)
{
    if (first)
        d->ptr = b & 0x7F;
    else
        mpu_regs[d->ptr++ & 0x7F] = b;
    return 1;
}

static uint8_t mpu_read(struct i2c_dev *d)
{
    uint8_t r = d->ptr++ & 0x7F;
    int awake = !(mpu_regs[0x6B] & 0x40);
    if (r >= 0x3B && r <= 0x48) { /* ACCEL_XOUT_H .. GYRO_ZOUT_L, big-endian; zero while asleep */
        if (!awake || (r >= 0x41 && r <= 0x42))
            return 0;
        int k = r < 0x41 ? (r - 0x3B) / 2 : 3 + (r - 0x43) / 2;
        uint16_t v = (uint16_t)imu_raw[k];
        return (r - 0x3B) % 2 == 0 ? (uint8_t)(v >> 8) : (uint8_t)v;
    }
    return mpu_regs[r];
}

static void ina_reset(void)
{
    memset(ina_regs, 0, sizeof ina_regs);
    ina_regs[0] = 0x399F;
}

static int ina_write(struct i2c_dev *d, uint8_t b, int first)
{
    if (first) {
        d->ptr = b;
        d->byte_index = 0;
        return b < 6;
    }
    if (d->ptr < 6 && d->ptr != 1 && d->ptr != 2 && d->ptr != 3 && d->ptr != 4) { /* config, calibration */
        if (d->byte_index == 0)
            ina_regs[d->ptr] = (uint16_t)(b << 8);
        else
            ina_regs[d->ptr] = (uint16_t)(ina_regs[d->ptr] | b);
    }
    d->byte_index ^= 1;
    return 1;
}

static uint8_t ina_read(struct i2c_dev *d)
{
    uint16_t v = 0;
    int cal = ina_regs[5] != 0;
    switch (d->ptr) {
    case 2: v = ina_raw[0]; break;
    case 3: v = cal ? ina_raw[2] : 0; break;
    case 4: v = cal ? ina_raw[1] : 0; break;
    case 1: v = 0; break;
    default: v = d->ptr < 6 ? ina_regs[d->ptr] : 0xFFFF; break;
    }
    uint8_t b = d->byte_index == 0 ? (uint8_t)(v >> 8) : (uint8_t)v;
    d->byte_index ^= 1;
    return b;
}

static struct i2c_dev devs[] = {
    {MPU_ADDR, 0, mpu_write, mpu_read, 0, 0},
    {INA_ADDR, 0, ina_write, ina_read, 0, 0},
};
#define NDEVS (sizeof devs / sizeof devs[0])
static int write_first;

static void twi_msg(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (getenv("SIM_TWI_TRACE"))
        fprintf(stderr, "%llu twi msg %02x addr %02x data %02x\n", (unsigned long long)now_cycle(), v.u.twi.msg, v.u.twi.addr, v.u.twi.data);
    if (v.u.twi.msg & TWI_COND_STOP)
        selected = NULL;
    if (v.u.twi.msg & TWI_COND_START) {
        selected = NULL;
        for (size_t i = 0; i < NDEVS; i++) {
            if (devs[i].present && devs[i].addr == (v.u.twi.addr >> 1)) {
                selected = &devs[i];
                write_first = !(v.u.twi.addr & 1);
                selected->byte_index = 0;
                avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
            }
        }
        return;
    }
    if (!selected)
        return;
    if (v.u.twi.msg & TWI_COND_WRITE) {
        int ack = selected->write(selected, v.u.twi.data, write_first);
        write_first = 0;
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, ack ? 1 : 0));
    } else if (v.u.twi.msg & TWI_COND_READ) {
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_READ, v.u.twi.addr, selected->read(selected)));
    }
}

/* A stuck bus: the START the firmware asks for never completes. simavr completes it with a timer
 * that raises TWINT; right behind it (same cycle, before the next instruction) TWINT is cleared
 * again and the status is "no state". */
static avr_cycle_count_t unraise_twint(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)param;
    avr_clear_interrupt(a, &twi->twi);
    avr_regbit_clear(a, twi->twi.raised);
    avr_regbit_setto_raw(a, twi->twsr, 0xF8);
    (void)when;
    return 0;
}

/* Port C inputs driven from outside (HX711 DOUT on PC0..3, SDA/SCL on PC4/5): registered as
 * simavr's "external" pin values, so that they win over the internal pull-ups whenever the
 * firmware writes PORTC or DDRC (simavr re-raises an input pin with its pull-up then). */
static uint8_t ext_c_value;

static int forcing; /* pin_changed: take the level without logging an edge */

static void drive_c(int bit, int level)
{
    ext_c_value = (uint8_t)(level ? ext_c_value | (1u << bit) : ext_c_value & ~(1u << bit));
    avr_ioport_external_t e = {.name = 'C', .mask = 0x3F, .value = ext_c_value};
    avr_ioctl(avr, AVR_IOCTL_IOPORT_SET_EXTERNAL('C'), &e);
    avr_irq_t *irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('C'), bit);
    if (forcing) /* after a reset the PIN register is cleared but the irq keeps its old value: an
                    irq raised to the value it has does not notify, so go through the other one */
        avr_raise_irq(irq, level ? 0 : 1);
    avr_raise_irq(irq, level ? 1 : 0);
}

/* The bus lines as the firmware's GPIO reads them: pulled up, SDA low while stuck. */
static void bus_lines(void)
{
    drive_c(4, !stuck_bus);
    drive_c(5, 1);
}

static void twi_status(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (getenv("SIM_TWI_TRACE"))
        fprintf(stderr, "%llu twi status %02x\n", (unsigned long long)now_cycle(), value);
    if (stuck_bus && (value == 0x08 || value == 0x10))
        avr_cycle_timer_register(avr, 0, unraise_twint, NULL);
}

/* ------------------------------------------------------------------ HX711 load cells */
static int n_lc;
static double lc_sps = 80.0;
static int32_t lc_raw[NLC_MAX];
struct hx711 {
    int index;
    int ready;    /* a conversion waits (DOUT low) */
    int bits;     /* rising edges since it started shifting */
    uint32_t data;
    int sck;
    uint64_t sck_rise;
};
static struct hx711 cells[NLC_MAX];

static void lc_dout(struct hx711 *c, int level)
{
    drive_c(c->index, level);
}

static avr_cycle_count_t lc_convert(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    struct hx711 *c = param;
    if (lc_sps <= 0) /* silent (SET LCSPS 0): no conversion, look again in 1 ms */
        return when + FREQ / 1000;
    if (c->bits == 0) { /* not being read: the new conversion replaces the old one */
        c->data = (uint32_t)lc_raw[c->index] & 0xFFFFFFu;
        c->ready = 1;
        lc_dout(c, 0);
    }
    return when + (avr_cycle_count_t)(FREQ / lc_sps);
}


static void lc_sck(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    struct hx711 *c = param;
    int v = value ? 1 : 0;
    if (v == c->sck)
        return;
    c->sck = v;
    if (v) {
        c->sck_rise = now_cycle();
        if (!c->ready)
            return;
        c->bits++;
        if (c->bits <= 24) {
            lc_dout(c, (int)((c->data >> (24 - c->bits)) & 1u));
        } else { /* 25th: channel A gain 128 next; DOUT high until the next conversion */
            c->bits = 0;
            c->ready = 0;
            lc_dout(c, 1);
        }
    } else if (now_cycle() - c->sck_rise > 60 * (FREQ / 1000000)) {
        fprintf(logf, "%llu HX711 %d POWERDOWN\n", (unsigned long long)now_cycle(), c->index + 1);
    }
}

/* simavr 1.6 keeps TWINT set when the firmware writes a one to it (the flag is "sticky" in its
 * interrupt model); the ATmega328P clears it (datasheet 22.9.2, write one to clear, as simavr's
 * later versions do). Called after the TWI's own handler of the TWCR write. */
static void twcr_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)addr;
    (void)param;
    if (v & (1u << twi->twi.raised.bit))
        avr_regbit_clear(a, twi->twi.raised);
}

static void devices_attach(void)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next) {
        if (io->kind && !strcmp(io->kind, "twi"))
            twi = (avr_twi_t *)io;
    }
    if (!twi) {
        fprintf(stderr, "simavr: no TWI module\n");
        exit(1);
    }
    avr_register_io_write(avr, twi->twi.raised.reg, twcr_write, NULL);
    twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_msg, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_STATUS), twi_status, NULL);
    for (int i = 0; i < NLC_MAX; i++) {
        cells[i].index = i;
        if (i < n_lc)
            avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), i), lc_sck, &cells[i]);
    }
}

/* Power-up state of the devices (also after an AVR reset: the board's reset button resets the
 * devices' view of the bus, not their registers; a power cycle is not modelled). */
static void devices_power_up(int registers)
{
    forcing = 1;
    bus_lines();
    if (registers) {
        mpu_reset();
        ina_reset();
    }
    selected = NULL;
    for (int i = 0; i < NLC_MAX; i++) {
        struct hx711 *c = &cells[i];
        c->ready = c->bits = c->sck = 0;
        lc_dout(c, 1); /* converting (fitted) or the pull-up of an open input (absent) */
        if (i < n_lc)
            avr_cycle_timer_register(avr, (avr_cycle_count_t)(FREQ / (lc_sps > 0 ? lc_sps : 80.0)), lc_convert, c);
    }
    forcing = 0;
}

static int parse_ints(const char *s, long *out, int n)
{
    int k = 0;
    char *end;
    while (k < n && *s) {
        out[k++] = strtol(s, &end, 0);
        if (end == s)
            return -1;
        s = *end == ',' ? end + 1 : end;
    }
    return k;
}

struct linebuf {
    char text[LINE_MAX_LOG];
    size_t len;
    uint64_t first;
};
static struct linebuf rx_line, tx_line;

static int cosim;

static void line_byte(struct linebuf *b, const char *tag, uint8_t c)
{
    if (b->len == 0)
        b->first = now_cycle();
    if (c == '\n') {
        b->text[b->len] = 0;
        fprintf(logf, "%llu %s %llu %s\n", (unsigned long long)now_cycle(), tag, (unsigned long long)b->first, b->text);
        if (cosim && tag[0] == 'T')
            printf("TX %llu %s\n", (unsigned long long)now_cycle(), b->text);
        b->len = 0;
        return;
    }
    if (b->len + 4 >= LINE_MAX_LOG)
        return;
    if (c >= 32 && c < 127 && c != '\\') {
        b->text[b->len++] = (char)c;
    } else { /* escaped: \xHH */
        snprintf(b->text + b->len, 5, "\\x%02x", c);
        b->len += 4;
    }
}

static void pin_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    struct pin *p = param;
    int v = value ? 1 : 0;
    if (v == p->level || (forcing && p->log_only)) {
        p->level = v;
        return;
    }
    p->level = v;
    fprintf(logf, "%llu PIN %s %d\n", (unsigned long long)now_cycle(), p->name, v);
    if (cosim && !p->log_only)
        printf("PIN %llu %s %d\n", (unsigned long long)now_cycle(), p->name, v);
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uint8_t c = (uint8_t)value;
    line_byte(&tx_line, "TX", c);
    for (; master_fd >= 0;) { /* the host reads continuously; a full pty buffer only delays us */
        ssize_t n = write(master_fd, &c, 1);
        if (n == 1 || (n < 0 && errno != EAGAIN && errno != EINTR))
            break;
        usleep(100);
    }
}

static void uart_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value)
        uart_xoff = 0;
}

static void uart_xoff_cb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value)
        uart_xoff = 1;
}

static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;
}

static avr_cycle_count_t slice_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)param;
    return when + SLICE;
}

static void on_signal(int sig)
{
    if (sig == SIGUSR1)
        want_reset = 1;
    else
        want_stop = 1;
}

static int load_hex(const char *path)
{
    ihex_chunk_p chunks = NULL;
    int n = read_ihex_chunks(path, &chunks);
    if (n <= 0)
        return -1;
    for (int i = 0; i < n; i++) {
        if (chunks[i].baseaddr < 0x800000) /* flash (no EEPROM section in our hex) */
            avr_loadcode(avr, chunks[i].data, chunks[i].size, chunks[i].baseaddr);
    }
    free_ihex_chunks(chunks);
    avr->pc = 0;
    return 0;
}

static double wall_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void do_reset(void)
{
    uint64_t c = now_cycle();
    fprintf(logf, "%llu RESET\n", (unsigned long long)c);
    for (size_t i = 0; i < NPINS; i++) {
        if (pins[i].level && !pins[i].log_only) { /* pins become inputs: the pulse ends */
            pins[i].level = 0;
            fprintf(logf, "%llu PIN %s 0\n", (unsigned long long)c, pins[i].name);
        }
    }
    cycle_base = c;
    avr_reset(avr);
    cycle_base = c - avr->cycle;
    rx_line.len = tx_line.len = 0;
    uart_xoff = 0;
    devices_power_up(0);
}

static int options(int argc, char **argv, double *speed, double *duration)
{
    long v[8];
    for (int i = 3; i < argc; i++) {
        const char *o = argv[i], *arg = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(o, "--imu")) {
            devs[0].present = 1;
        } else if (!strcmp(o, "--ina")) {
            devs[1].present = 1;
        } else if (!strcmp(o, "--stuck-bus")) {
            stuck_bus = 1;
        } else if (!strcmp(o, "--cosim")) {
            cosim = 1;
        } else if (!arg) {
            fprintf(stderr, "option %s needs a value\n", o);
            return -1;
        } else {
            i++;
            if (!strcmp(o, "--speed"))
                *speed = atof(arg);
            else if (!strcmp(o, "--duration-s"))
                *duration = atof(arg);
            else if (!strcmp(o, "--loadcells") && parse_ints(arg, v, 1) == 1 && v[0] >= 0 && v[0] <= NLC_MAX)
                n_lc = (int)v[0];
            else if (!strcmp(o, "--lc-sps") && atof(arg) > 0)
                lc_sps = atof(arg);
            else if (!strcmp(o, "--imu-raw") && parse_ints(arg, v, 6) == 6)
                for (int k = 0; k < 6; k++)
                    imu_raw[k] = (int16_t)v[k];
            else if (!strcmp(o, "--ina-raw") && parse_ints(arg, v, 3) == 3)
                for (int k = 0; k < 3; k++)
                    ina_raw[k] = (uint16_t)v[k];
            else if (!strcmp(o, "--lc-raw") && parse_ints(arg, v, NLC_MAX) >= 1) {
                int n = parse_ints(arg, v, NLC_MAX);
                for (int k = 0; k < n; k++)
                    lc_raw[k] = (int32_t)v[k];
            } else {
                fprintf(stderr, "bad option %s %s\n", o, arg);
                return -1;
            }
        }
    }
    return 0;
}

static int run_cosim(avr_irq_t *uart_in);

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: %s FIRMWARE.hex LOG [--speed F] [--duration-s S] [--imu] [--ina] [--loadcells N] "
                        "[--lc-sps R] [--imu-raw ..] [--ina-raw ..] [--lc-raw ..] [--stuck-bus] [--cosim]\n", argv[0]);
        return 2;
    }
    double speed = 1.0, duration = 0.0;
    if (options(argc, argv, &speed, &duration))
        return 2;
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        fprintf(stderr, "simavr: no atmega328p core\n");
        return 1;
    }
    avr_init(avr);
    avr->frequency = FREQ;
    avr->log = 0;
    if (load_hex(argv[1]) != 0) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 1;
    }
    logf = fopen(argv[2], "w");
    if (!logf) {
        perror(argv[2]);
        return 1;
    }
    setvbuf(logf, NULL, _IOFBF, 1 << 16);

    /* UART 0: no console echo, no usleep in the firmware's polling of UCSR0A */
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff_cb, NULL);
    avr_irq_t *uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    for (size_t i = 0; i < NPINS; i++)
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(pins[i].port), pins[i].bit), pin_changed, &pins[i]);
    devices_attach();
    devices_power_up(1);
    if (cosim)
        return run_cosim(uart_in);

    master_fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (master_fd < 0 || grantpt(master_fd) || unlockpt(master_fd)) {
        perror("pty");
        return 1;
    }
    const char *slave = ptsname(master_fd);
    int slave_fd = open(slave, O_RDWR | O_NOCTTY); /* kept open: the master survives host closes */
    struct termios tio;
    if (slave_fd < 0 || tcgetattr(slave_fd, &tio)) {
        perror(slave);
        return 1;
    }
    cfmakeraw(&tio);
    tcsetattr(slave_fd, TCSANOW, &tio);
    fcntl(master_fd, F_SETFL, fcntl(master_fd, F_GETFL) | O_NONBLOCK);

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGUSR1, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);

    /* see the main loop below */
    avr->sleep = no_sleep;
    avr_cycle_timer_register(avr, SLICE, slice_timer, NULL);
    /* power-up: let the firmware initialise its UART before the host can talk */
    while (now_cycle() < FREQ / 100) {
        int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
            fprintf(stderr, "AVR stopped during start-up (state %d)\n", st);
            return 1;
        }
    }
    printf("PTY %s\n", slave);
    fflush(stdout);

    /* The core's own sleep callback would usleep inside avr_run; pacing is done here instead,
     * in slices of SLICE cycles (a cycle timer bounds how far a sleeping CPU jumps ahead, so host
     * bytes are delivered within one slice of their arrival). */
    uint8_t pending[256];
    size_t npend = 0, ipend = 0;
    double t0 = wall_s(), last_flush = t0;
    for (;;) {
        uint64_t slice_end = now_cycle() + SLICE;
        while (now_cycle() < slice_end) {
            int st = avr_run(avr);
            if (st == cpu_Done || st == cpu_Crashed) {
                fprintf(logf, "%llu CRASHED %d\n", (unsigned long long)now_cycle(), st);
                fclose(logf);
                return 1;
            }
        }
        if (want_stop)
            break;
        if (want_reset) {
            want_reset = 0;
            do_reset();
            avr_cycle_timer_register(avr, SLICE, slice_timer, NULL); /* the reset cleared it */
        }
        double sim = (double)now_cycle() / FREQ;
        if (duration > 0 && sim >= duration)
            break;
        double ahead = sim / speed - (wall_s() - t0);
        if (ipend == npend) {
            struct timeval tv = {0, ahead > 0 ? (long)(ahead * 1e6) : 0};
            fd_set rd;
            FD_ZERO(&rd);
            FD_SET(master_fd, &rd);
            if (select(master_fd + 1, &rd, NULL, NULL, &tv) > 0) {
                ssize_t n = read(master_fd, pending, sizeof pending);
                npend = n > 0 ? (size_t)n : 0;
                ipend = 0;
            }
        } else if (ahead > 0) {
            struct timespec ts = {0, (long)(ahead * 1e9)};
            nanosleep(&ts, NULL);
        }
        while (ipend < npend && !uart_xoff) {
            line_byte(&rx_line, "RX", pending[ipend]);
            avr_raise_irq(uart_in, pending[ipend++]);
        }
        double w = wall_s();
        if (w - last_flush > 0.2) {
            fflush(logf);
            last_flush = w;
        }
    }
    fprintf(logf, "%llu END\n", (unsigned long long)now_cycle());
    fclose(logf);
    close(slave_fd);
    close(master_fd);
    return 0;
}

/* ------------------------------------------------------------------ co-simulation (lockstep)
 * Commands on stdin, one per line; events on stdout (docs/protocol.md, "Co-simulation harness").
 * Simulated time advances only in STEP; host lines (RX) enter the UART at its baud rate during the
 * following STEPs. */
static int run_cosim(avr_irq_t *uart_in)
{
    static uint8_t rxq[1 << 16];
    size_t rq_head = 0, rq_len = 0;
    char buf[1024];
    long v[8];
    avr->sleep = no_sleep;
    avr_cycle_timer_register(avr, SLICE, slice_timer, NULL);
    setvbuf(stdout, NULL, _IOFBF, 1 << 16);
    printf("READY %llu\n", (unsigned long long)now_cycle());
    fflush(stdout);
    while (fgets(buf, sizeof buf, stdin)) {
        size_t n = strlen(buf);
        while (n && (buf[n - 1] == '\n' || buf[n - 1] == '\r'))
            buf[--n] = 0;
        if (!strncmp(buf, "STEP ", 5)) {
            double us = atof(buf + 5);
            uint64_t end = now_cycle() + (uint64_t)(us * (FREQ / 1000000) + 0.5);
            while (now_cycle() < end) {
                uint64_t slice_end = now_cycle() + SLICE < end ? now_cycle() + SLICE : end;
                while (now_cycle() < slice_end) {
                    int st = avr_run(avr);
                    if (st == cpu_Done || st == cpu_Crashed) {
                        fprintf(logf, "%llu CRASHED %d\n", (unsigned long long)now_cycle(), st);
                        printf("CRASHED %llu %d\n", (unsigned long long)now_cycle(), st);
                        fclose(logf);
                        fflush(stdout);
                        return 1;
                    }
                }
                while (rq_len && !uart_xoff) {
                    uint8_t c = rxq[rq_head];
                    rq_head = (rq_head + 1) % sizeof rxq;
                    rq_len--;
                    line_byte(&rx_line, "RX", c);
                    avr_raise_irq(uart_in, c);
                }
            }
            printf("DONE %llu\n", (unsigned long long)now_cycle());
            fflush(stdout);
        } else if (!strncmp(buf, "RX ", 3)) {
            for (size_t i = 3; i <= n && rq_len < sizeof rxq; i++) {
                rxq[(rq_head + rq_len) % sizeof rxq] = i < n ? (uint8_t)buf[i] : (uint8_t)'\n';
                rq_len++;
            }
        } else if (!strncmp(buf, "SET IMU ", 8) && parse_ints(buf + 8, v, 6) == 6) {
            for (int k = 0; k < 6; k++)
                imu_raw[k] = (int16_t)v[k];
        } else if (!strncmp(buf, "SET INA ", 8) && parse_ints(buf + 8, v, 3) == 3) {
            for (int k = 0; k < 3; k++)
                ina_raw[k] = (uint16_t)v[k];
        } else if (!strncmp(buf, "SET LC ", 7) && parse_ints(buf + 7, v, NLC_MAX) >= 1) {
            int k = parse_ints(buf + 7, v, NLC_MAX);
            for (int i = 0; i < k; i++)
                lc_raw[i] = (int32_t)v[i];
        } else if (!strncmp(buf, "SET LCSPS ", 10) && atof(buf + 10) >= 0) {
            lc_sps = atof(buf + 10);
        } else if (!strcmp(buf, "SET STUCK 1") || !strcmp(buf, "SET STUCK 0")) {
            stuck_bus = buf[10] == '1';
            bus_lines();
        } else if (!strcmp(buf, "RESET")) {
            do_reset();
            avr_cycle_timer_register(avr, SLICE, slice_timer, NULL);
            rq_len = 0;
            printf("DONE %llu\n", (unsigned long long)now_cycle());
            fflush(stdout);
        } else if (!strcmp(buf, "QUIT")) {
            break;
        } else {
            printf("ERROR %llu unknown command: %s\n", (unsigned long long)now_cycle(), buf);
            fflush(stdout);
        }
    }
    fprintf(logf, "%llu END\n", (unsigned long long)now_cycle());
    fclose(logf);
    printf("END %llu\n", (unsigned long long)now_cycle());
    fflush(stdout);
    return 0;
}
