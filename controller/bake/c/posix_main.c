/* puppetrig baked show player: the POSIX hardware layer (a serial port or pseudo-terminal through termios,
 * clock_gettime) and its main. Usage:
 *
 *   puppetrig_show [--port PATH] [--baud N] [--fast | --sim-clock] [--timeout-ms N] [--stop-at TICK] [--tap FILE]
 *
 * --port: the bus (default /dev/ttyUSB0, or -DPR_DEFAULT_PORT=... at build); a pseudo-terminal from `puppetrig emulate RIG` works too.
 * --fast: ticks follow each other as fast as the bus answers (tests); without it the show runs in real time.
 * --sim-clock: the player's clock is simulated (tests): a wait for a deadline jumps to it, and a millisecond
 * with no reply byte advances it a millisecond, so the schedule is the real one without waiting for it.
 * --stop-at: the stop input at that show tick (tests). --tap: every packet sent, one line each, "T_US HEX".
 * Standard input: `g` is the trigger, `s` the stop input;
 * SIGINT / SIGTERM are the stop input too (brake to rest, then the rig's on_stop; exit 130 / 143).
 * Exit status: 0 the show ended, 4 a servo fault or a bus error, 2 bad arguments.
 */
#define _DEFAULT_SOURCE
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "player.h"

#ifndef PR_DEFAULT_PORT
#define PR_DEFAULT_PORT "/dev/ttyUSB0"
#endif

typedef struct {
    int fd;
    int sim_clock;          /* 1: now_us is sim_us (--sim-clock) */
    uint32_t sim_us;
    FILE *tap;              /* --tap, or NULL */
    long stop_at;           /* show tick of the simulated stop input, or -1 */
    const pr_player *player;
} posix_ctx;

static volatile sig_atomic_t stop_signal = 0;

static void on_signal(int signum) { stop_signal = signum; }

static uint32_t posix_now_us(void *ctx) {
    struct timespec ts;
    if (((posix_ctx *)ctx)->sim_clock) return ((posix_ctx *)ctx)->sim_us;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u);
}

static int posix_write(void *ctx, const uint8_t *data, size_t n) {
    posix_ctx *c = (posix_ctx *)ctx;
    size_t done = 0, k;
    if (c->tap) {
        fprintf(c->tap, "%lu ", (unsigned long)posix_now_us(ctx));
        for (k = 0; k < n; ++k) fprintf(c->tap, "%02x", data[k]);
        fputc('\n', c->tap);
    }
    while (done < n) {
        ssize_t k = write(c->fd, data + done, n - done);
        if (k < 0) {
            struct pollfd p;
            if (errno != EAGAIN && errno != EINTR) return -1;
            p.fd = c->fd;
            p.events = POLLOUT;
            (void)poll(&p, 1, 10);
            continue;
        }
        done += (size_t)k;
    }
    (void)tcdrain(c->fd);
    return (int)n;
}

/* The bytes there now, waiting at most 1 ms for some (so a reply's wait does not spin a core). */
static int posix_read(void *ctx, uint8_t *data, size_t cap) {
    posix_ctx *c = (posix_ctx *)ctx;
    struct pollfd p;
    ssize_t k;
    p.fd = c->fd;
    p.events = POLLIN;
    if (poll(&p, 1, 1) <= 0) {
        c->sim_us += 1000u; /* a simulated clock moves on while the bus is silent, so replies time out */
        return 0;
    }
    k = read(c->fd, data, cap);
    if (k < 0) return (errno == EAGAIN || errno == EINTR) ? 0 : -1;
    return (int)k;
}

static int posix_input(void *ctx) {
    posix_ctx *c = (posix_ctx *)ctx;
    int bits = 0;
    char buf[16];
    ssize_t k, i;
    if (stop_signal) bits |= PR_INPUT_STOP;
    if (c->stop_at >= 0 && c->player->phase == PR_PHASE_SHOW && (long)c->player->tick >= c->stop_at)
        bits |= PR_INPUT_STOP;
    k = read(STDIN_FILENO, buf, sizeof buf);
    for (i = 0; i < k; ++i) {
        if (buf[i] == 'g') bits |= PR_INPUT_GO;
        if (buf[i] == 's') bits |= PR_INPUT_STOP;
    }
    return bits;
}

static void posix_wait_until(void *ctx, uint32_t deadline_us) {
    posix_ctx *c = (posix_ctx *)ctx;
    int32_t left;
    if (c->sim_clock) {
        if ((int32_t)(deadline_us - c->sim_us) > 0) c->sim_us = deadline_us;
        return;
    }
    left = (int32_t)(deadline_us - posix_now_us(ctx));
    if (left > 0) {
        struct timespec ts;
        ts.tv_sec = left / 1000000;
        ts.tv_nsec = (long)(left % 1000000) * 1000L;
        (void)nanosleep(&ts, NULL);
    }
}

static void posix_event(void *ctx, pr_event event, int32_t value) {
    static const char *const on_stop[] = {"hold", "relax"};
    (void)ctx;
    switch (event) {
    case PR_EV_READY: fprintf(stderr, "ready: %ld joints, torque on\n", (long)value); break;
    case PR_EV_SOFT_START: fprintf(stderr, "soft start: %ld ticks\n", (long)value); break;
    case PR_EV_SHOW_START: fprintf(stderr, "show: %ld ticks\n", (long)value); break;
    case PR_EV_SHOW_END: fprintf(stderr, "show end: %ld ticks sent\n", (long)value); break;
    case PR_EV_BRAKE: fprintf(stderr, "stop input at show tick %ld: braking\n", (long)value); break;
    case PR_EV_ON_STOP: fprintf(stderr, "on_stop: %s\n", on_stop[value & 1]); break;
    case PR_EV_FAULT: fprintf(stderr, "fault: servo %ld does not answer\n", (long)value); break;
    case PR_EV_LATE: fprintf(stderr, "late: %ld ticks skipped\n", (long)value); break;
    }
}

static speed_t baud_constant(long baud) {
    switch (baud) {
    case 57600: return B57600;
    case 115200: return B115200;
#ifdef B1000000
    case 1000000: return B1000000;
    case 2000000: return B2000000;
    case 3000000: return B3000000;
    case 4000000: return B4000000;
#endif
    default: return 0;
    }
}

static int open_bus(const char *path, long baud) {
    struct termios tio;
    speed_t speed = baud_constant(baud);
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (fd < 0) return -1;
    if (tcgetattr(fd, &tio) == 0) {
        cfmakeraw(&tio);
        tio.c_cflag |= CLOCAL | CREAD;
        if (speed != 0) {
            (void)cfsetispeed(&tio, speed);
            (void)cfsetospeed(&tio, speed);
        }
        (void)tcsetattr(fd, TCSANOW, &tio);
    }
    return fd;
}

int main(int argc, char **argv) {
    static pr_player player; /* static: a few kB off the stack; the core itself allocates nothing */
    const pr_show *show = &pr_baked_show;
    const char *port = PR_DEFAULT_PORT;
    long baud = (long)show->baud, timeout_ms = 10;
    posix_ctx ctx;
    pr_hal hal;
    pr_error err;
    int i, fast = 0;
    ctx.stop_at = -1;
    ctx.sim_clock = 0;
    ctx.sim_us = 0;
    ctx.tap = NULL;
    for (i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--port") == 0 && i + 1 < argc) port = argv[++i];
        else if (strcmp(argv[i], "--baud") == 0 && i + 1 < argc) baud = strtol(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "--timeout-ms") == 0 && i + 1 < argc) timeout_ms = strtol(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "--stop-at") == 0 && i + 1 < argc) ctx.stop_at = strtol(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "--fast") == 0) fast = 1;
        else if (strcmp(argv[i], "--sim-clock") == 0) ctx.sim_clock = 1;
        else if (strcmp(argv[i], "--tap") == 0 && i + 1 < argc) {
            if ((ctx.tap = fopen(argv[++i], "w")) == NULL) {
                fprintf(stderr, "--tap: cannot write %s: %s\n", argv[i], strerror(errno));
                return 2;
            }
        }
        else {
            fprintf(stderr, "usage: %s [--port PATH] [--baud N] [--fast | --sim-clock] [--timeout-ms N] "
                    "[--stop-at TICK] [--tap FILE]\n", argv[0]);
            return 2;
        }
    }
    ctx.fd = open_bus(port, baud);
    if (ctx.fd < 0) {
        fprintf(stderr, "%s: cannot open %s: %s (is the bus plugged in, or `puppetrig emulate RIG` running?)\n",
                show->name, port, strerror(errno));
        return 4;
    }
    ctx.player = &player;
    (void)fcntl(STDIN_FILENO, F_SETFL, fcntl(STDIN_FILENO, F_GETFL) | O_NONBLOCK);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    hal.ctx = &ctx;
    hal.now_us = posix_now_us;
    hal.write = posix_write;
    hal.read = posix_read;
    hal.direction = NULL; /* a U2D2 or a pseudo-terminal switches direction itself */
    hal.input = posix_input;
    hal.wait_until_us = posix_wait_until;
    hal.event = posix_event;
    fprintf(stderr, "%s: %u joints, %lu ticks at %lu us on %s\n", show->name, (unsigned)show->n_joints,
            (unsigned long)show->n_ticks, (unsigned long)show->dt_us, port);
    err = pr_begin(&player, show, &hal, (uint32_t)timeout_ms * 1000u, (uint8_t)fast);
    if (err == PR_OK) err = pr_run(&player);
    close(ctx.fd);
    if (ctx.tap) fclose(ctx.tap);
    if (err != PR_OK) {
        fprintf(stderr, "%s: stopped: %s\n", show->name, err == PR_ERR_FAULT ? "a servo fault (on_fault: stop)" :
                err == PR_ERR_TIMEOUT ? "a servo did not answer" : "a bus error");
        return 4;
    }
    return stop_signal ? 128 + (int)stop_signal : 0;
}
