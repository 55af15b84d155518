/* A test harness for the baked player's core: one command a line on stdin, one answer a line on stdout, so
 * a test drives thousands of cases through one process launch (tests/bake/cbuild.py builds it).
 *
 *   C HEX                          crc16 of the bytes
 *   I ID INST HEX                  an instruction packet (hex)
 *   W ADDRESS SIZE N ID V ...      a Sync Write packet (hex)
 *   L LO HI SMAX HS FOLLOW P0 N T1 .. TN    the limiter from rest at P0: N commands (all Q16)
 *   B LO HI SMAX HS FOLLOW P S      the brake target of a limiter at P with step S
 *   S N (LO HI SMAX HS FOLLOW FROM TO) x N  the soft start's ticks
 *   M FROM TO K N                  the minimum-jerk path at tick K of N
 *   G POS LO HI                    a goal in whole ticks
 *   D N HEX                        the first N decoded goals of a stream (Q16)
 *   T ITERS JOINTS HEX             ns a tick of decode + limit + Sync Write pack for JOINTS servos
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "player.h"

static char *next(void) { return strtok(NULL, " \t\r\n"); }
static long num(void) { char *t = next(); return t ? strtol(t, NULL, 10) : 0; }

static size_t unhex(const char *hex, uint8_t *out, size_t cap) {
    size_t n = 0;
    while (hex && hex[0] && hex[1] && n < cap) {
        unsigned v;
        if (sscanf(hex, "%2x", &v) != 1) break;
        out[n++] = (uint8_t)v;
        hex += 2;
    }
    return n;
}

static void put_hex(const uint8_t *data, size_t n) {
    size_t k;
    for (k = 0; k < n; ++k) printf("%02x", data[k]);
    printf("\n");
}

static void read_joint(pr_joint *j) {
    j->id = 1;
    j->lo_q16 = (int32_t)num();
    j->hi_q16 = (int32_t)num();
    j->smax_q16 = (int32_t)num();
    j->hs_q16 = (int32_t)num();
    j->follow_q16 = (int32_t)num();
    j->limit_lo = 0;
    j->limit_hi = 4095;
    j->profile_velocity = 0;
}

static uint8_t buf[1 << 20];

static void timing(void) {
    static pr_joint joints[PR_MAX_JOINTS];
    static pr_limiter lim[PR_MAX_JOINTS];
    static pr_decoder dec[PR_MAX_JOINTS];
    static int32_t goal[PR_MAX_JOINTS];
    static uint8_t packet[PR_PACKET_MAX];
    long iters = num(), k;
    int n = (int)num(), j;
    size_t len = unhex(next(), buf, sizeof buf), total = 0;
    struct timespec a, b;
    for (j = 0; j < n; ++j) {
        joints[j].id = (uint8_t)(j + 1);
        joints[j].lo_q16 = 0;
        joints[j].hi_q16 = 4095 * 65536;
        joints[j].smax_q16 = 20 * 65536;
        joints[j].hs_q16 = 2 * 65536;
        joints[j].follow_q16 = 3 * 65536;
        pr_decoder_start(&dec[j], buf, buf + len);
        pr_limiter_reset(&lim[j], pr_decoder_next(&dec[j]));
    }
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (k = 0; k < iters; ++k) {
        for (j = 0; j < n; ++j) {
            if (dec[j].at >= dec[j].end && dec[j].i >= dec[j].len) pr_decoder_start(&dec[j], buf, buf + len);
            goal[j] = pr_goal_ticks(pr_limiter_step(&lim[j], &joints[j], pr_decoder_next(&dec[j])), 0, 4095);
        }
        total += pr_sync_write(packet, sizeof packet, 116, 4, joints, (uint8_t)n, goal);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.3f %lu\n", ((double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec)) / (double)iters,
           (unsigned long)total);
}

int main(void) {
    static uint8_t out[PR_PACKET_MAX * 4];
    static int32_t values[PR_MAX_JOINTS];
    static pr_joint joints[PR_MAX_JOINTS];
    static int32_t from[PR_MAX_JOINTS], to[PR_MAX_JOINTS];
    char *line = NULL;
    size_t cap = 0;
    while (getline(&line, &cap, stdin) > 0) {
        char *cmd = strtok(line, " \t\r\n");
        if (!cmd) continue;
        if (cmd[0] == 'C') {
            size_t n = unhex(next(), buf, sizeof buf);
            printf("%u\n", (unsigned)pr_crc16(buf, n, 0));
        } else if (cmd[0] == 'I') {
            uint8_t id = (uint8_t)num(), inst = (uint8_t)num();
            size_t n = unhex(next(), buf, sizeof buf);
            put_hex(out, pr_encode_instruction(out, sizeof out, id, inst, buf, n));
        } else if (cmd[0] == 'W') {
            uint16_t address = (uint16_t)num(), size = (uint16_t)num();
            uint8_t n = (uint8_t)num(), j;
            for (j = 0; j < n; ++j) {
                joints[j].id = (uint8_t)num();
                values[j] = (int32_t)num();
            }
            put_hex(out, pr_sync_write(out, sizeof out, address, size, joints, n, values));
        } else if (cmd[0] == 'L') {
            pr_joint joint;
            pr_limiter lim;
            long n, k;
            read_joint(&joint);
            pr_limiter_reset(&lim, (int32_t)num());
            n = num();
            for (k = 0; k < n; ++k) printf(k ? " %ld" : "%ld", (long)pr_limiter_step(&lim, &joint, (int32_t)num()));
            printf("\n");
        } else if (cmd[0] == 'B') {
            pr_joint joint;
            pr_limiter lim;
            read_joint(&joint);
            lim.p = (int32_t)num();
            lim.s = (int32_t)num();
            lim.tgt = lim.p;
            lim.st = 0;
            printf("%ld\n", (long)pr_brake_target(&lim, &joint));
        } else if (cmd[0] == 'S') {
            pr_show show;
            uint8_t n = (uint8_t)num(), j;
            memset(&show, 0, sizeof show);
            for (j = 0; j < n; ++j) {
                read_joint(&joints[j]);
                from[j] = (int32_t)num();
                to[j] = (int32_t)num();
            }
            show.n_joints = n;
            show.joints = joints;
            printf("%lu\n", (unsigned long)pr_soft_start_ticks(&show, from, to));
        } else if (cmd[0] == 'M') {
            int32_t a = (int32_t)num(), b = (int32_t)num();
            uint32_t k = (uint32_t)num(), n = (uint32_t)num();
            printf("%ld\n", (long)pr_min_jerk_q16(a, b, k, n));
        } else if (cmd[0] == 'G') {
            int32_t pos = (int32_t)num(), lo = (int32_t)num(), hi = (int32_t)num();
            printf("%ld\n", (long)pr_goal_ticks(pos, lo, hi));
        } else if (cmd[0] == 'D') {
            pr_decoder dec;
            long n = num(), k;
            size_t len = unhex(next(), buf, sizeof buf);
            pr_decoder_start(&dec, buf, buf + len);
            for (k = 0; k < n; ++k) printf(k ? " %ld" : "%ld", (long)pr_decoder_next(&dec));
            printf("\n");
        } else if (cmd[0] == 'T') {
            timing();
        }
        fflush(stdout);
    }
    free(line);
    return 0;
}
