/* safety.c - see safety.h.  Mirrored line by line in agent/board/core.py. */
#include "safety.h"

#include <string.h>

#include "../config.h"

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFF);
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    put_u16(p, (uint16_t)(v & 0xFFFFu));
    put_u16(p + 2, (uint16_t)(v >> 16));
}

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)get_u16(p) | ((uint32_t)get_u16(p + 2) << 16);
}

static void sat_inc(uint16_t *counter)
{
    if (*counter != 0xFFFFu)
        (*counter)++;
}

/* Encode and hand one frame to the transport; the sequence number advances even when a
 * droppable frame is refused, so the host sees the gap. */
static int send(board_t *b, uint8_t type, const uint8_t *payload, uint8_t len, uint8_t droppable)
{
    uint8_t buf[PROTO_MAX_FRAME];
    size_t n = frame_encode(buf, sizeof(buf), b->tx_seq, type, payload, len);
    b->tx_seq++;
    return b->emit(b->emit_ctx, buf, (uint8_t)n, droppable);
}

static uint8_t flags(const board_t *b)
{
    return (uint8_t)((b->session ? FLAG_SESSION : 0) | (b->armed ? FLAG_ARMED : 0) |
                     (b->hb_fresh ? FLAG_HEARTBEAT : 0));
}

static void send_hello(board_t *b)
{
    uint8_t p[LEN_HELLO];
    p[0] = PROTO_VERSION;
    p[1] = FW_VERSION_MAJOR;
    p[2] = FW_VERSION_MINOR;
    p[3] = FW_VERSION_PATCH;
    p[4] = b->reset_cause;
    p[5] = flags(b);
    p[6] = b->alarms;
    p[7] = IMU_ACCEL_FS_SEL;
    p[8] = IMU_GYRO_FS_SEL;
    p[9] = IMU_PERIOD_MS;
    put_u16(p + 10, HEARTBEAT_TIMEOUT_MS);
    put_u16(p + 12, CLAW_HOLD_MS);
    put_u32(p + 14, b->now_ms);
    send(b, MSG_HELLO, p, LEN_HELLO, 0);
}

static void send_status(board_t *b)
{
    uint8_t p[LEN_STATUS];
    put_u32(p, b->now_ms);
    p[4] = flags(b);
    p[5] = b->claw[CLAW_RIGHT];
    p[6] = b->claw[CLAW_LEFT];
    p[7] = b->alarms;
    p[8] = b->imu_health;
    p[9] = b->reset_cause;
    put_u16(p + 10, b->parser.n_bad_frames);
    put_u16(p + 12, b->n_rejected);
    put_u16(p + 14, b->parser.n_dropped_bytes);
    put_u16(p + 16, b->n_tx_dropped);
    send(b, MSG_STATUS, p, LEN_STATUS, 0);
}

static void send_ack(board_t *b, uint8_t type, const frame_t *f, uint16_t cmd_id, uint8_t reason)
{
    uint8_t p[LEN_ACK];
    p[0] = f->type;
    p[1] = f->seq;
    put_u16(p + 2, cmd_id);
    p[4] = reason;
    send(b, type, p, LEN_ACK, 0);
}

static void close_all(board_t *b)
{
    for (uint8_t c = 0; c < CLAW_COUNT; c++)
        b->claw[c] = CLAW_CLOSED;
}

static int is_command(uint8_t type)
{
    return type == MSG_ARM || type == MSG_DISARM || type == MSG_CLAW;
}

/* Exact payload length of a host message type, or -1 if the type is not one. */
static int expected_len(uint8_t type)
{
    switch (type) {
    case MSG_HEARTBEAT: return LEN_HEARTBEAT;
    case MSG_ARM: return LEN_ARM;
    case MSG_DISARM: return LEN_DISARM;
    case MSG_CLAW: return LEN_CLAW;
    case MSG_STATUS_REQ: return LEN_STATUS_REQ;
    default: return -1;
    }
}

/* Refuse a CRC-valid frame: counted, and answered by NACK (commands) or ERROR (others). */
static void reject(board_t *b, const frame_t *f, uint16_t cmd_id, uint8_t reason)
{
    sat_inc(&b->n_rejected);
    if (is_command(f->type)) {
        send_ack(b, MSG_NACK, f, cmd_id, reason);
    } else {
        uint8_t p[LEN_ERROR] = {reason, f->type, f->seq};
        send(b, MSG_ERROR, p, LEN_ERROR, 0);
    }
}

static void handle_hello(board_t *b, const frame_t *f)
{
    /* A new session starts from the safe state whatever came before. */
    close_all(b);
    b->armed = 0;
    b->hb_fresh = 0;
    b->session = (uint8_t)(f->payload[0] == PROTO_VERSION);
    if (b->session)
        b->last_seq = f->seq;
    send_hello(b);
}

static void handle_claw(board_t *b, const frame_t *f, uint16_t cmd_id)
{
    uint8_t c = f->payload[0];
    uint8_t action = f->payload[1];
    uint32_t deadline_ms = get_u32(f->payload + 4);
    if (c >= CLAW_COUNT || action > ACTION_OPEN) {
        send_ack(b, MSG_NACK, f, cmd_id, REASON_BAD_ARGUMENT);
        return;
    }
    if (action == ACTION_CLOSE) {
        b->claw[c] = CLAW_CLOSED;
        send_ack(b, MSG_ACK, f, cmd_id, REASON_OK);
        return;
    }
    if (!b->armed) {
        send_ack(b, MSG_NACK, f, cmd_id, REASON_NOT_ARMED);
        return;
    }
    if (!b->hb_fresh) {
        send_ack(b, MSG_NACK, f, cmd_id, REASON_NO_HEARTBEAT);
        return;
    }
    if ((int32_t)(deadline_ms - b->now_ms) < 0) {
        send_ack(b, MSG_NACK, f, cmd_id, REASON_EXPIRED);
        return;
    }
    /* Opening an open claw does not extend its hold time. */
    if (b->claw[c] == CLAW_CLOSED) {
        b->claw[c] = CLAW_OPEN;
        b->claw_opened_ms[c] = b->now_ms;
    }
    send_ack(b, MSG_ACK, f, cmd_id, REASON_OK);
}

static void handle(board_t *b, const frame_t *f)
{
    if (f->type == MSG_HOST_HELLO) {
        if (f->len != LEN_HOST_HELLO)
            reject(b, f, 0, REASON_BAD_LENGTH);
        else
            handle_hello(b, f);
        return;
    }
    int want = expected_len(f->type);
    uint16_t cmd_id = (f->type == MSG_CLAW && f->len == LEN_CLAW) ? get_u16(f->payload + 2) : 0;
    if (want < 0) {
        reject(b, f, cmd_id, REASON_UNKNOWN_TYPE);
        return;
    }
    if (f->len != (uint8_t)want) {
        reject(b, f, cmd_id, REASON_BAD_LENGTH);
        return;
    }
    if (!b->session) {
        reject(b, f, cmd_id, REASON_NO_SESSION);
        return;
    }
    uint8_t delta = (uint8_t)(f->seq - b->last_seq);
    if (delta == 0 || delta > PROTO_SEQ_WINDOW) {
        reject(b, f, cmd_id, REASON_OUT_OF_SEQUENCE);
        return;
    }
    b->last_seq = f->seq;
    switch (f->type) {
    case MSG_HEARTBEAT:
        b->hb_fresh = 1;
        b->last_hb_ms = b->now_ms;
        send_status(b);
        break;
    case MSG_STATUS_REQ:
        send_status(b);
        break;
    case MSG_ARM:
        if (!b->hb_fresh) {
            send_ack(b, MSG_NACK, f, 0, REASON_NO_HEARTBEAT);
        } else {
            b->armed = 1;
            b->alarms = 0;
            send_ack(b, MSG_ACK, f, 0, REASON_OK);
        }
        break;
    case MSG_DISARM:
        b->armed = 0;
        close_all(b);
        send_ack(b, MSG_ACK, f, 0, REASON_OK);
        break;
    case MSG_CLAW:
        handle_claw(b, f, cmd_id);
        break;
    default:
        break; /* unreachable: expected_len() refused every other type */
    }
}

static void set_imu_health(board_t *b, uint8_t health)
{
    if (b->imu_health != health) {
        b->imu_health = health;
        send_status(b);
    }
}

void board_init(board_t *b, uint8_t reset_cause, uint32_t now_ms, board_emit_fn emit, void *ctx)
{
    memset(b, 0, sizeof(*b));
    frame_parser_init(&b->parser);
    b->emit = emit;
    b->emit_ctx = ctx;
    b->now_ms = now_ms;
    b->reset_cause = reset_cause;
    b->imu_health = IMU_UNKNOWN;
    b->alarms = (uint8_t)(reset_cause == RESET_WATCHDOG ? ALARM_WATCHDOG : 0);
    close_all(b);
    send_hello(b);
}

void board_tick(board_t *b, uint32_t now_ms)
{
    b->now_ms = now_ms;
    if (b->hb_fresh && (uint32_t)(now_ms - b->last_hb_ms) >= HEARTBEAT_LAPSE_MS) {
        b->hb_fresh = 0;
        b->armed = 0;
        close_all(b);
        b->alarms |= ALARM_LINK_LOST;
        uint8_t p[LEN_ALARM] = {ALARM_LINK_LOST, b->alarms};
        send(b, MSG_ALARM, p, LEN_ALARM, 0);
    }
    uint8_t closed = 0;
    for (uint8_t c = 0; c < CLAW_COUNT; c++) {
        if (b->claw[c] == CLAW_OPEN && (uint32_t)(now_ms - b->claw_opened_ms[c]) >= CLAW_HOLD_MS) {
            b->claw[c] = CLAW_CLOSED;
            closed = 1;
        }
    }
    if (closed)
        send_status(b);
}

void board_rx_byte(board_t *b, uint8_t byte, uint32_t now_ms)
{
    frame_t f;
    board_tick(b, now_ms);
    frame_parser_push(&b->parser, byte);
    while (frame_parser_next(&b->parser, &f))
        handle(b, &f);
}

void board_imu_result(board_t *b, uint32_t now_ms, uint32_t now_us, int ok, const int16_t raw[6])
{
    board_tick(b, now_ms);
    if (!ok) {
        b->imu_same = 0;
        b->imu_have_last = 0;
        if (b->imu_fails < 0xFF)
            b->imu_fails++;
        if (b->imu_fails >= IMU_FAIL_LIMIT)
            set_imu_health(b, IMU_ABSENT);
        return;
    }
    b->imu_fails = 0;
    if (b->imu_have_last && memcmp(raw, b->imu_last, sizeof(b->imu_last)) == 0) {
        if (b->imu_same < 0xFF)
            b->imu_same++;
    } else {
        b->imu_same = 0;
        memcpy(b->imu_last, raw, sizeof(b->imu_last));
        b->imu_have_last = 1;
    }
    if (b->imu_same >= IMU_STUCK_SAMPLES - 1) {
        set_imu_health(b, IMU_STUCK);
        return;
    }
    set_imu_health(b, IMU_OK);
    uint8_t p[LEN_IMU];
    put_u32(p, b->imu_counter);
    put_u32(p + 4, now_us);
    for (uint8_t i = 0; i < 6; i++)
        put_u16(p + 8 + 2 * i, (uint16_t)raw[i]);
    b->imu_counter++;
    if (!send(b, MSG_IMU, p, LEN_IMU, 1))
        sat_inc(&b->n_tx_dropped);
}
