/* Hardware-in-the-loop harness: the servo board firmware (.hex) on a simulated ATmega328P
 * (libsimavr), its UART bridged to a pseudo-terminal, its pins traced with cycle timestamps.
 *
 *   sim_board FIRMWARE.hex LOG [--speed F] [--duration-s S]
 *
 * Prints "PTY /dev/pts/N" on stdout once the board has run 10 ms (its UART is set up); the host
 * opens that device as its serial port. The simulation is paced to F x real time (default 1) so the host's timeouts and the
 * firmware's watchdog see the same clock. SIGUSR1 resets the AVR (the reset button / DTR pulse of
 * an Arduino); SIGTERM or SIGINT ends the run.
 *
 * LOG has one event per line, times in CPU cycles at 16 MHz since the start (resets included):
 *   <cycle> PIN <D4|D5|D6|D7|D13> <0|1>   output level of a servo pin or the LED
 *   <cycle> RX <first_cycle> <text>        host line pushed into the UART (cycle of its newline);
 *                                          bytes outside printable ASCII and backslash as \xHH
 *   <cycle> TX <first_cycle> <text>        line written by the firmware (cycle of its newline)
 *   <cycle> RESET                          AVR reset (every output drops: pins become inputs)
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
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_hex.h>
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
};
static struct pin pins[] = {
    {'D', 4, "D4", 0}, {'D', 5, "D5", 0}, {'D', 6, "D6", 0}, {'D', 7, "D7", 0}, {'B', 5, "D13", 0},
};
#define NPINS (sizeof pins / sizeof pins[0])

static uint64_t now_cycle(void) { return cycle_base + avr->cycle; }

struct linebuf {
    char text[LINE_MAX_LOG];
    size_t len;
    uint64_t first;
};
static struct linebuf rx_line, tx_line;

static void line_byte(struct linebuf *b, const char *tag, uint8_t c)
{
    if (b->len == 0)
        b->first = now_cycle();
    if (c == '\n') {
        b->text[b->len] = 0;
        fprintf(logf, "%llu %s %llu %s\n", (unsigned long long)now_cycle(), tag, (unsigned long long)b->first, b->text);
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
    if (v == p->level)
        return;
    p->level = v;
    fprintf(logf, "%llu PIN %s %d\n", (unsigned long long)now_cycle(), p->name, v);
}

static void uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    uint8_t c = (uint8_t)value;
    line_byte(&tx_line, "TX", c);
    for (;;) { /* the host reads continuously; a full pty buffer only delays us */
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
        if (pins[i].level) { /* pins become inputs: the pulse ends */
            pins[i].level = 0;
            fprintf(logf, "%llu PIN %s 0\n", (unsigned long long)c, pins[i].name);
        }
    }
    cycle_base = c;
    avr_reset(avr);
    cycle_base = c - avr->cycle;
    rx_line.len = tx_line.len = 0;
    uart_xoff = 0;
}

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: %s FIRMWARE.hex LOG [--speed F] [--duration-s S]\n", argv[0]);
        return 2;
    }
    double speed = 1.0, duration = 0.0;
    for (int i = 3; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "--speed"))
            speed = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "--duration-s"))
            duration = atof(argv[i + 1]);
        else {
            fprintf(stderr, "unknown option %s\n", argv[i]);
            return 2;
        }
    }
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
