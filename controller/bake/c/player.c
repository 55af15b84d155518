/* puppetrig baked show player: the portable core. See player.h; the Python reference of each integer step is
 * controller/bake/fixed.py (limiter, soft start, goals) and controller/bake/codec.py (the decoder). */
#include "player.h"

#define ONE_Q16 65536
#define INST_WRITE 0x03
#define INST_SYNC_READ 0x82
#define INST_SYNC_WRITE 0x83
#define INST_STATUS 0x55
#define BROADCAST_ID 0xFE
#define OPERATING_MODE_POSITION 3
/* 20/sqrt(3) to 7 digits: the soft start's acceleration bound (safety.py MIN_JERK_PEAK_ACCEL / fraction 1/2). */
#define MIN_JERK_ACCEL_NUM 11547005LL
#define MIN_JERK_ACCEL_DEN 1000000LL

/* --- integer helpers ----------------------------------------------------------------------------------- */
static int64_t clamp64(int64_t x, int64_t lo, int64_t hi) {
    x = x < lo ? lo : x;
    return x > hi ? hi : x;
}

static int64_t abs64(int64_t x) { return x < 0 ? -x : x; }

/* n / d rounded half away from zero, d > 0 (C division truncates; shifts of negatives are not portable). */
static int64_t round_div(int64_t n, int64_t d) {
    return n >= 0 ? (n + d / 2) / d : -((-n + d / 2) / d);
}

/* floor(sqrt(x)), exactly, bit by bit. */
static uint64_t isqrt64(uint64_t x) {
    uint64_t root = 0, bit = (uint64_t)1 << 62;
    while (bit > x) bit >>= 2;
    while (bit != 0) {
        if (x >= root + bit) {
            x -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    return root;
}

/* --- the limiter (controller/limiter.py `_step_joints`, in Q16 ticks and exact integers) -------------- */
/* Largest step that can still stop within q >= 0: q/m + (m-1)*hs/2, m the ticks of that stop, the largest
 * m >= 1 with m(m-1)*hs/2 <= q (safety.py's inverse braking bound; hs is even, so hs/2 is exact). */
static int64_t brake_room(int64_t q, int64_t hs) {
    int64_t y = (2 * q) / hs;
    int64_t m = ((int64_t)isqrt64((uint64_t)(4 * y + 1)) + 1) / 2;
    return q / m + (m - 1) * (hs / 2);
}

void pr_limiter_reset(pr_limiter *lim, int32_t pos_q16) {
    lim->p = lim->tgt = pos_q16;
    lim->s = lim->st = 0;
}

int32_t pr_limiter_step(pr_limiter *lim, const pr_joint *joint, int32_t target_q16) {
    int64_t p = lim->p, lo = joint->lo_q16, hi = joint->hi_q16, hs = joint->hs_q16, smax = joint->smax_q16;
    int64_t x = clamp64(target_q16, lo, hi);
    int64_t st = x - lim->tgt;                       /* the target's own step this tick */
    int64_t vt = abs64(st - lim->st) <= joint->follow_q16 ? st : 0; /* followed while a motion, not a jump */
    int64_t rel = (x - p) - vt;
    /* a start outside the range takes the present position as the end it is beyond */
    int64_t end_hi = hi > p ? hi : p, end_lo = -lo > -p ? -lo : -p;
    int64_t sb0 = brake_room(end_hi - p, hs), sb1 = brake_room(end_lo + p, hs), sb2 = brake_room(abs64(rel), hs);
    int64_t v = (rel < 0 ? -sb2 : sb2) + vt;
    int64_t up = sb0 < smax ? sb0 : smax, down = -(sb1 < smax ? sb1 : smax);
    int64_t c, coast;
    v = v < down ? down : v;
    v = v > up ? up : v;
    c = p + v;
    c = c < -end_lo ? -end_lo : c;
    c = c > end_hi ? end_hi : c;
    coast = p + lim->s;                              /* the acceleration window, applied last */
    c = c < coast - hs ? coast - hs : c;
    c = c > coast + hs ? coast + hs : c;
    lim->s = (int32_t)(c - p);
    lim->p = (int32_t)c;
    lim->tgt = (int32_t)x;
    lim->st = (int32_t)st;
    return (int32_t)c;
}

/* Where the joint comes to rest braking at its acceleration limit from now, inside the range. */
int32_t pr_brake_target(const pr_limiter *lim, const pr_joint *joint) {
    int64_t speed = abs64(lim->s), hs = joint->hs_q16;
    int64_t n = speed / hs;
    int64_t distance = n * speed - hs * n * (n + 1) / 2;
    int64_t at = lim->p + (lim->s < 0 ? -distance : distance);
    return (int32_t)clamp64(at, joint->lo_q16, joint->hi_q16);
}

/* Ticks of the synchronized minimum-jerk move at half the limits (safety.py soft_start): the largest over the
 * joints of ceil(15/8 * d / (smax/2)) and ceil(sqrt(10/sqrt(3) * d / (hs/2))), at least 1. */
uint32_t pr_soft_start_ticks(const pr_show *show, const int32_t *from_q16, const int32_t *to_q16) {
    int64_t n_max = 1;
    uint8_t j;
    for (j = 0; j < show->n_joints; ++j) {
        const pr_joint *joint = &show->joints[j];
        int64_t d = abs64((int64_t)to_q16[j] - from_q16[j]);
        int64_t n_speed = (15 * d + 4LL * joint->smax_q16 - 1) / (4LL * joint->smax_q16);
        int64_t need = MIN_JERK_ACCEL_NUM * d, per = (int64_t)joint->hs_q16 * MIN_JERK_ACCEL_DEN;
        int64_t n_accel = (int64_t)isqrt64((uint64_t)(need / per));
        while (n_accel * n_accel * per < need) ++n_accel;
        if (n_speed > n_max) n_max = n_speed;
        if (n_accel > n_max) n_max = n_accel;
    }
    return (uint32_t)n_max;
}

/* The minimum-jerk path at tick k of n: from + (to - from) * s(k/n), s(t) = t^3 (10 - 15 t + 6 t^2), Q30. */
int32_t pr_min_jerk_q16(int32_t from_q16, int32_t to_q16, uint32_t k, uint32_t n) {
    const int64_t one = (int64_t)1 << 30;
    int64_t tau, t2, t3, inner, s;
    if (k >= n) return to_q16;
    tau = ((int64_t)k * one) / n;
    t2 = (tau * tau) >> 30;
    t3 = (t2 * tau) >> 30;
    inner = 10 * one - 15 * tau + 6 * t2;
    s = (t3 * inner) >> 30;
    return (int32_t)(from_q16 + round_div(((int64_t)to_q16 - from_q16) * s, one));
}

/* A goal in whole ticks: rounded half up, then inside the Min/Max Position Limits the joint was given. */
int32_t pr_goal_ticks(int32_t pos_q16, int32_t lo, int32_t hi) {
    int64_t v = (int64_t)pos_q16 + ONE_Q16 / 2;
    int64_t ticks = v / ONE_Q16;
    if (v < 0 && v % ONE_Q16 != 0) ticks -= 1; /* floor, not truncation */
    return (int32_t)clamp64(ticks, lo, hi);
}

/* --- the decoder: LEB128 varints, zigzag signed; per joint a first knot (p Q4, m Q8), then segments of
 * (length, dp Q4, dm Q8), each a cubic Hermite from the last knot to the new one ------------------------ */
static uint32_t read_varint(pr_decoder *dec) {
    uint32_t value = 0;
    unsigned shift = 0;
    while (dec->at < dec->end && shift < 35) {
        uint8_t byte = *dec->at++;
        value |= (uint32_t)(byte & 0x7F) << shift;
        if (!(byte & 0x80)) return value;
        shift += 7;
    }
    dec->at = dec->end; /* malformed: the stream ends here and the joint holds */
    return 0;
}

static int32_t read_signed(pr_decoder *dec) {
    uint32_t z = read_varint(dec);
    return (int32_t)(z >> 1) ^ -(int32_t)(z & 1);
}

int pr_decoder_start(pr_decoder *dec, const uint8_t *data, const uint8_t *end) {
    dec->at = data;
    dec->end = end;
    dec->pk_q4 = read_signed(dec);
    dec->m_q8 = read_signed(dec);
    dec->x_q16 = dec->pk_q4 * 4096;
    dec->s_q16 = dec->d_q16 = 0;             /* at rest before tick 0 */
    dec->len = dec->i = 0;
    dec->first = 1;
    return dec->at <= dec->end && data < end ? 0 : -1;
}

/* The next segment's header and fields (codec.py read_segment); 0 when the stream ends (the joint holds). */
static int next_segment(pr_decoder *dec) {
    uint32_t header;
    if (dec->at >= dec->end) return 0;
    header = read_varint(dec);
    if (header == 0) return 0;
    dec->len = header >> 1;
    dec->kind = (uint8_t)(header & 1);
    dec->i = 0;
    if (dec->kind == PR_SEGMENT_CUBIC) {
        dec->x0_q16 = dec->x_q16;
        dec->m0_q8 = dec->m_q8;
        dec->p1_q4 = dec->pk_q4 + read_signed(dec);
        dec->m1_q8 = dec->m_q8 + read_signed(dec);
    } else {
        dec->run_q16 = dec->d_q16 + read_signed(dec);
    }
    return 1;
}

/* Tick i of L of the cubic Hermite from x0 (Q16, slope m0 Q8) to p1 (Q4, slope m1 Q8): p(i) * L^3 with the
 * basis scaled by L^3 (slopes are per tick, so times L), the knot and slopes in Q16 by * 4096 and * 256. */
static int64_t cubic_q16(const pr_decoder *dec) {
    int64_t L = dec->len, I = dec->i, a, b, c, d, num;
    a = 2 * I * I * I - 3 * I * I * L + L * L * L;
    b = (I * I * I - 2 * I * I * L + I * L * L) * L;
    c = 3 * I * I * L - 2 * I * I * I;
    d = (I * I * I - I * I * L) * L;
    num = a * dec->x0_q16 + 256 * (b * dec->m0_q8 + c * 16 * dec->p1_q4 + d * dec->m1_q8);
    return round_div(num, L * L * L);
}

int32_t pr_decoder_next(pr_decoder *dec) {
    int64_t v, step;
    if (dec->first) {
        dec->first = 0;
        return dec->x_q16;
    }
    if (dec->i >= dec->len && !next_segment(dec)) return dec->x_q16; /* after the last segment: hold */
    dec->i += 1;
    if (dec->kind == PR_SEGMENT_RUN) v = (int64_t)dec->x_q16 + dec->s_q16 + dec->run_q16;
    else v = dec->i == dec->len ? (int64_t)dec->p1_q4 * 4096 : cubic_q16(dec);
    step = v - dec->x_q16;
    dec->d_q16 = (int32_t)(step - dec->s_q16);
    dec->s_q16 = (int32_t)step;
    dec->x_q16 = (int32_t)v;
    if (dec->i == dec->len) {   /* the knot the next segment starts from */
        if (dec->kind == PR_SEGMENT_CUBIC) {
            dec->pk_q4 = dec->p1_q4;
            dec->m_q8 = dec->m1_q8;
        } else {
            dec->pk_q4 = (int32_t)round_div(dec->x_q16, 4096);
            dec->m_q8 = (int32_t)round_div(2 * (int64_t)dec->s_q16 + dec->d_q16, 512);
        }
    }
    return (int32_t)v;
}

/* --- Protocol 2.0 (controller/dynamixel/protocol.py) ----------------------------------------------------- */
uint16_t pr_crc16(const uint8_t *data, size_t n, uint16_t crc) {
    size_t i;
    int bit;
    for (i = 0; i < n; ++i) {
        crc ^= (uint16_t)(data[i] << 8);
        for (bit = 0; bit < 8; ++bit) crc = (uint16_t)((crc & 0x8000) ? (crc << 1) ^ 0x8005 : crc << 1);
    }
    return crc;
}

/* FF FF FD 00 | id | LEN | INST PARAMS (stuffed: an FD after each FF FF FD) | CRC; 0 when it does not fit. */
size_t pr_encode_instruction(uint8_t *out, size_t cap, uint8_t id, uint8_t instruction,
                             const uint8_t *params, size_t n_params) {
    size_t n = 7, k;
    uint16_t crc;
    uint8_t prev1 = instruction, prev2 = 0; /* the two body bytes before the current one */
    if (cap < 10 + n_params) return 0;
    out[0] = 0xFF; out[1] = 0xFF; out[2] = 0xFD; out[3] = 0x00; out[4] = id;
    out[n++] = instruction;
    for (k = 0; k < n_params; ++k) {
        uint8_t byte = params[k];
        if (n + 4 > cap) return 0;
        out[n++] = byte;
        if (byte == 0xFD && k >= 1 && prev1 == 0xFF && prev2 == 0xFF) out[n++] = 0xFD;
        prev2 = prev1;
        prev1 = byte;
    }
    if (n + 2 > cap) return 0;
    out[5] = (uint8_t)((n - 7 + 2) & 0xFF);
    out[6] = (uint8_t)((n - 7 + 2) >> 8);
    crc = pr_crc16(out, n, 0);
    out[n++] = (uint8_t)(crc & 0xFF);
    out[n++] = (uint8_t)(crc >> 8);
    return n;
}

static void put_le(uint8_t *at, int32_t value, uint16_t size) {
    uint32_t v = (uint32_t)value;
    uint16_t k;
    for (k = 0; k < size; ++k) at[k] = (uint8_t)(v >> (8 * k));
}

size_t pr_sync_write(uint8_t *out, size_t cap, uint16_t address, uint16_t size,
                     const pr_joint *joints, uint8_t n_joints, const int32_t *values) {
    uint8_t params[4 + PR_MAX_JOINTS * 5];
    size_t n = 4;
    uint8_t j;
    if (size > 4 || n_joints > PR_MAX_JOINTS) return 0;
    put_le(params, address, 2);
    put_le(params + 2, size, 2);
    for (j = 0; j < n_joints; ++j) {
        params[n++] = joints[j].id;
        put_le(params + n, values[j], size);
        n += size;
    }
    return pr_encode_instruction(out, cap, BROADCAST_ID, INST_SYNC_WRITE, params, n);
}

/* --- the bus: requests out, status packets in ----------------------------------------------------------- */
static void emit(const pr_player *pl, pr_event event, int32_t value) {
    if (pl->hal->event) pl->hal->event(pl->hal->ctx, event, value);
}

static pr_error send(pr_player *pl, const uint8_t *data, size_t n) {
    const pr_hal *hal = pl->hal;
    int sent;
    if (n == 0) return PR_ERR_WRITE;
    pl->rx_n = 0; /* whatever came before this request is stale */
    if (hal->direction) hal->direction(hal->ctx, 1);
    sent = hal->write(hal->ctx, data, n);
    if (hal->direction) hal->direction(hal->ctx, 0);
    return sent < 0 ? PR_ERR_WRITE : PR_OK;
}

/* Cut one status packet off the front of the receive buffer. 1: found (id, error, params unstuffed),
 * 0: need more bytes, -1: a bad CRC (the packet is dropped). Garbage before a header is skipped. */
static int take_status(pr_player *pl, uint8_t *id, uint8_t *error, uint8_t *params, size_t cap, size_t *n_params) {
    size_t start = 0, length, total, k, out = 0;
    uint16_t crc;
    while (start + 4 <= pl->rx_n && !(pl->rx[start] == 0xFF && pl->rx[start + 1] == 0xFF &&
                                      pl->rx[start + 2] == 0xFD && pl->rx[start + 3] == 0x00)) ++start;
    if (start > 0) {
        for (k = start; k < pl->rx_n; ++k) pl->rx[k - start] = pl->rx[k];
        pl->rx_n -= start;
    }
    if (pl->rx_n < 7) return 0;
    length = (size_t)pl->rx[5] | ((size_t)pl->rx[6] << 8);
    total = 7 + length;
    if (length < 4 || total > PR_PACKET_MAX) { /* not a status packet: resynchronise past this header */
        pl->rx[0] = 0;
        return 0;
    }
    if (pl->rx_n < total) return 0;
    crc = pr_crc16(pl->rx, total - 2, 0);
    if ((uint16_t)(pl->rx[total - 2] | (pl->rx[total - 1] << 8)) != crc || pl->rx[7] != INST_STATUS) {
        for (k = total; k < pl->rx_n; ++k) pl->rx[k - total] = pl->rx[k];
        pl->rx_n -= total;
        return -1;
    }
    *id = pl->rx[4];
    *error = pl->rx[8];
    for (k = 9; k < total - 2; ++k) {
        if (k >= 12 && pl->rx[k] == 0xFD && pl->rx[k - 1] == 0xFD && pl->rx[k - 2] == 0xFF && pl->rx[k - 3] == 0xFF)
            continue; /* the stuffed FD */
        if (out < cap) params[out++] = pl->rx[k];
    }
    *n_params = out;
    for (k = total; k < pl->rx_n; ++k) pl->rx[k - total] = pl->rx[k];
    pl->rx_n -= total;
    return 1;
}

/* Read bytes until a status packet arrives or the deadline passes. */
static pr_error receive(pr_player *pl, uint32_t deadline_us, uint8_t *id, uint8_t *error,
                        uint8_t *params, size_t cap, size_t *n_params) {
    const pr_hal *hal = pl->hal;
    for (;;) {
        int got = take_status(pl, id, error, params, cap, n_params);
        if (got == 1) return PR_OK;
        if (got < 0) return PR_ERR_CRC;
        if ((int32_t)(hal->now_us(hal->ctx) - deadline_us) >= 0) return PR_ERR_TIMEOUT;
        if (pl->rx_n < PR_PACKET_MAX) {
            int n = hal->read(hal->ctx, pl->rx + pl->rx_n, PR_PACKET_MAX - pl->rx_n);
            if (n < 0) return PR_ERR_WRITE;
            pl->rx_n += (size_t)n;
        } else {
            pl->rx_n = 0;
        }
    }
}

/* A Write to one servo, acknowledged, tried PR_TRIES times. */
static pr_error write_item(pr_player *pl, uint8_t j, uint16_t address, int32_t value, uint16_t size) {
    uint8_t params[6], reply[8], id, error;
    size_t n, got;
    int attempt;
    pr_error err = PR_ERR_TIMEOUT;
    put_le(params, address, 2);
    put_le(params + 2, value, size);
    n = pr_encode_instruction(pl->packet, PR_PACKET_MAX, pl->show->joints[j].id, INST_WRITE, params, 2u + size);
    for (attempt = 0; attempt < PR_TRIES; ++attempt) {
        uint32_t deadline;
        if ((err = send(pl, pl->packet, n)) != PR_OK) return err;
        deadline = pl->hal->now_us(pl->hal->ctx) + pl->timeout_us;
        do {
            err = receive(pl, deadline, &id, &error, reply, sizeof reply, &got);
        } while (err == PR_OK && id != pl->show->joints[j].id);
        if (err == PR_OK) return (error & 0x7F) ? PR_ERR_STATUS : PR_OK;
    }
    return err;
}

/* One Sync Read of every Present Position; `answered` counts the servos that replied. */
static pr_error read_present(pr_player *pl, uint8_t *answered_mask, uint8_t *answered) {
    const pr_show *show = pl->show;
    uint8_t params[4 + PR_MAX_JOINTS], reply[8], id, error, j;
    size_t n, got;
    uint32_t deadline;
    pr_error err;
    put_le(params, show->table->present_position, 2);
    put_le(params + 2, 4, 2);
    for (j = 0; j < show->n_joints; ++j) {
        params[4 + j] = show->joints[j].id;
        answered_mask[j] = 0;
    }
    *answered = 0;
    n = pr_encode_instruction(pl->packet, PR_PACKET_MAX, BROADCAST_ID, INST_SYNC_READ, params, 4u + show->n_joints);
    if ((err = send(pl, pl->packet, n)) != PR_OK) return err;
    deadline = pl->hal->now_us(pl->hal->ctx) + pl->timeout_us;
    while (*answered < show->n_joints) {
        err = receive(pl, deadline, &id, &error, reply, sizeof reply, &got);
        if (err == PR_ERR_TIMEOUT || err == PR_ERR_WRITE) return err == PR_ERR_WRITE ? err : PR_OK;
        if (err != PR_OK || got != 4 || (error & 0x7F)) continue;
        for (j = 0; j < show->n_joints; ++j) {
            if (show->joints[j].id == id && !answered_mask[j]) {
                pl->present[j] = (int32_t)((uint32_t)reply[0] | ((uint32_t)reply[1] << 8) |
                                           ((uint32_t)reply[2] << 16) | ((uint32_t)reply[3] << 24));
                answered_mask[j] = 1;
                *answered += 1;
            }
        }
    }
    return PR_OK;
}

static pr_error sync_write_all(pr_player *pl, uint16_t address, uint16_t size, const int32_t *values) {
    size_t n = pr_sync_write(pl->packet, PR_PACKET_MAX, address, size, pl->show->joints, pl->show->n_joints, values);
    return send(pl, pl->packet, n);
}

static pr_error torque_all(pr_player *pl, int32_t on) {
    int32_t values[PR_MAX_JOINTS];
    uint8_t j;
    for (j = 0; j < pl->show->n_joints; ++j) values[j] = on;
    return sync_write_all(pl, pl->show->table->torque_enable, 1, values);
}

/* --- the player ------------------------------------------------------------------------------------------ */
pr_error pr_apply_on_stop(pr_player *pl) {
    pr_error err;
    pl->phase = PR_PHASE_DONE;
    emit(pl, PR_EV_ON_STOP, (int32_t)pl->show->on_stop);
    if (pl->show->on_stop == PR_ON_STOP_RELAX) return torque_all(pl, 0);
    /* hold, as the host's bus does: goals at the pose last read, then torque on */
    if ((err = sync_write_all(pl, pl->show->table->goal_position, 4, pl->present)) != PR_OK) return err;
    return torque_all(pl, 1);
}

/* Configure one servo as controller/dynamixel/bus.py `_configure` does (EEPROM items with torque off). */
static pr_error configure(pr_player *pl, uint8_t j) {
    const pr_table *t = pl->show->table;
    struct { uint16_t address, size; int32_t value; } items[9];
    pr_error err;
    int k;
    items[0].address = t->torque_enable; items[0].size = 1; items[0].value = 0;
    items[1].address = t->return_delay; items[1].size = 1; items[1].value = 0;
    items[2].address = t->operating_mode; items[2].size = 1; items[2].value = OPERATING_MODE_POSITION;
    items[3].address = t->drive_mode; items[3].size = 1; items[3].value = 0;
    items[4].address = t->min_limit; items[4].size = 4; items[4].value = pl->limit_lo[j];
    items[5].address = t->max_limit; items[5].size = 4; items[5].value = pl->limit_hi[j];
    items[6].address = t->profile_velocity; items[6].size = 4; items[6].value = pl->show->joints[j].profile_velocity;
    items[7].address = t->profile_acceleration; items[7].size = 4; items[7].value = 0;
    items[8].address = t->watchdog; items[8].size = 1; items[8].value = pl->show->watchdog_20ms;
    for (k = 0; k < 9; ++k)
        if ((err = write_item(pl, j, items[k].address, items[k].value, items[k].size)) != PR_OK) return err;
    return PR_OK;
}

static void plan_soft_start(pr_player *pl) {
    const pr_show *show = pl->show;
    uint8_t j;
    for (j = 0; j < show->n_joints; ++j) {
        const pr_joint *joint = &show->joints[j];
        pr_decoder first;
        int32_t to;
        pr_decoder_start(&first, show->stream + show->offsets[j], show->stream + show->offsets[j + 1]);
        to = pr_decoder_next(&first);
        pl->soft_from_q16[j] = pl->lim[j].p;
        pl->soft_to_q16[j] = (int32_t)clamp64(to, joint->lo_q16, joint->hi_q16);
    }
    pl->soft_ticks = pr_soft_start_ticks(show, pl->soft_from_q16, pl->soft_to_q16);
    pl->phase = PR_PHASE_SOFT;
    pl->tick = 0;
    emit(pl, PR_EV_SOFT_START, (int32_t)pl->soft_ticks);
}

pr_error pr_begin(pr_player *pl, const pr_show *show, const pr_hal *hal, uint32_t timeout_us, uint8_t fast) {
    uint8_t mask[PR_MAX_JOINTS], answered = 0, j;
    int attempt;
    pr_error err = PR_OK;
    if (show->n_joints == 0 || show->n_joints > PR_MAX_JOINTS) return PR_ERR_DATA;
    pl->show = show;
    pl->hal = hal;
    pl->timeout_us = timeout_us;
    pl->fast = fast;
    pl->phase = PR_PHASE_WAIT;
    pl->tick = pl->soft_ticks = 0;
    pl->faulted = 0;
    pl->rx_n = 0;
    for (attempt = 0; attempt < PR_TRIES && answered < show->n_joints; ++attempt)
        if ((err = read_present(pl, mask, &answered)) == PR_ERR_WRITE) return err;
    for (j = 0; j < show->n_joints; ++j) {
        if (!mask[j]) {
            emit(pl, PR_EV_FAULT, show->joints[j].id);
            return PR_ERR_TIMEOUT;
        }
        /* the limits widened to take in where the servo is now (bus.py _configure) */
        pl->limit_lo[j] = pl->present[j] < show->joints[j].limit_lo ? pl->present[j] : show->joints[j].limit_lo;
        pl->limit_hi[j] = pl->present[j] > show->joints[j].limit_hi ? pl->present[j] : show->joints[j].limit_hi;
        pl->silent[j] = 0;
        pl->goal[j] = pl->present[j];
        pr_limiter_reset(&pl->lim[j], pl->present[j] * ONE_Q16);
    }
    for (j = 0; j < show->n_joints; ++j)
        if ((err = configure(pl, j)) != PR_OK) {
            emit(pl, PR_EV_FAULT, show->joints[j].id);
            return err;
        }
    if ((err = sync_write_all(pl, show->table->goal_position, 4, pl->present)) != PR_OK) return err;
    if ((err = torque_all(pl, 1)) != PR_OK) return err;
    emit(pl, PR_EV_READY, show->n_joints);
    if (show->trigger == PR_TRIGGER_ALWAYS) plan_soft_start(pl);
    return PR_OK;
}

/* The present positions, and the servos that stopped answering (on_fault: stop ends the show). */
static pr_error track(pr_player *pl) {
    uint8_t mask[PR_MAX_JOINTS], answered, j;
    pr_error err = read_present(pl, mask, &answered);
    if (err != PR_OK) return err;
    for (j = 0; j < pl->show->n_joints; ++j) {
        pl->silent[j] = mask[j] ? 0 : (uint8_t)(pl->silent[j] < 255 ? pl->silent[j] + 1 : 255);
        if (pl->silent[j] == PR_LOST_AFTER_TICKS) {
            emit(pl, PR_EV_FAULT, pl->show->joints[j].id);
            if (pl->show->on_fault == PR_ON_FAULT_STOP) {
                pl->faulted = 1;
                pr_apply_on_stop(pl);
                return PR_ERR_FAULT;
            }
        }
    }
    return PR_OK;
}

static void start_show(pr_player *pl) {
    const pr_show *show = pl->show;
    uint8_t j;
    for (j = 0; j < show->n_joints; ++j)
        pr_decoder_start(&pl->dec[j], show->stream + show->offsets[j], show->stream + show->offsets[j + 1]);
    pl->phase = PR_PHASE_SHOW;
    pl->tick = 0;
    emit(pl, PR_EV_SHOW_START, (int32_t)show->n_ticks);
}

static int32_t target_of(pr_player *pl, uint8_t j) {
    switch (pl->phase) {
    case PR_PHASE_SOFT:
        return pr_min_jerk_q16(pl->soft_from_q16[j], pl->soft_to_q16[j], pl->tick + 1, pl->soft_ticks);
    case PR_PHASE_SHOW:
        return pr_decoder_next(&pl->dec[j]);
    case PR_PHASE_BRAKE:
        return pr_brake_target(&pl->lim[j], &pl->show->joints[j]);
    default:
        return pl->lim[j].p;
    }
}

/* After the tick's write: the next phase. */
static pr_error advance(pr_player *pl) {
    const pr_show *show = pl->show;
    uint8_t j, moving = 0;
    switch (pl->phase) {
    case PR_PHASE_SOFT:
        if (++pl->tick >= pl->soft_ticks) start_show(pl);
        break;
    case PR_PHASE_SHOW:
        if (++pl->tick < show->n_ticks) break;
        emit(pl, PR_EV_SHOW_END, (int32_t)pl->tick);
        if (!show->loop) return pr_apply_on_stop(pl);
        if (show->trigger == PR_TRIGGER_ALWAYS) plan_soft_start(pl);
        else pl->phase = PR_PHASE_WAIT;
        break;
    case PR_PHASE_BRAKE:
        for (j = 0; j < show->n_joints; ++j) moving |= pl->lim[j].s != 0;
        if (!moving) return pr_apply_on_stop(pl);
        break;
    default:
        break;
    }
    return PR_OK;
}

pr_error pr_tick(pr_player *pl) {
    const pr_show *show = pl->show;
    int input;
    uint8_t j;
    pr_error err;
    if (pl->phase == PR_PHASE_DONE) return PR_OK;
    if ((err = track(pl)) != PR_OK) return err;
    input = pl->hal->input ? pl->hal->input(pl->hal->ctx) : 0;
    if (input & PR_INPUT_STOP) {
        if (pl->phase == PR_PHASE_WAIT) return pr_apply_on_stop(pl);
        if (pl->phase != PR_PHASE_BRAKE) {
            emit(pl, PR_EV_BRAKE, (int32_t)pl->tick);
            pl->phase = PR_PHASE_BRAKE;
        }
    } else if ((input & PR_INPUT_GO) && pl->phase == PR_PHASE_WAIT) {
        plan_soft_start(pl);
    }
    for (j = 0; j < show->n_joints; ++j) {   /* every phase at the rig's limits */
        int32_t command = pr_limiter_step(&pl->lim[j], &show->joints[j], target_of(pl, j));
        pl->goal[j] = pr_goal_ticks(command, pl->limit_lo[j], pl->limit_hi[j]);
    }
    if ((err = sync_write_all(pl, show->table->goal_position, 4, pl->goal)) != PR_OK) return err;
    return advance(pl);
}

pr_error pr_run(pr_player *pl) {
    const pr_hal *hal = pl->hal;
    pr_error err;
    pl->deadline_us = hal->now_us(hal->ctx);
    while (pl->phase != PR_PHASE_DONE) {
        if (!pl->fast) {
            uint32_t late;
            if (hal->wait_until_us) hal->wait_until_us(hal->ctx, pl->deadline_us);
            while ((int32_t)(hal->now_us(hal->ctx) - pl->deadline_us) < 0) {}
            late = (hal->now_us(hal->ctx) - pl->deadline_us) / pl->show->dt_us;
            if (late > 0 && pl->phase == PR_PHASE_SHOW) {
                /* whole ticks missed: skip to the tick due now rather than send a burst (player.py) */
                uint32_t k, left = pl->show->n_ticks - 1 - pl->tick;
                uint8_t j;
                late = late < left ? late : left;
                for (k = 0; k < late; ++k)
                    for (j = 0; j < pl->show->n_joints; ++j) (void)pr_decoder_next(&pl->dec[j]);
                pl->tick += late;
                pl->deadline_us += late * pl->show->dt_us;
                emit(pl, PR_EV_LATE, (int32_t)late);
            }
        }
        if ((err = pr_tick(pl)) != PR_OK) return err;
        pl->deadline_us += pl->show->dt_us;
    }
    return pl->faulted ? PR_ERR_FAULT : PR_OK;
}
