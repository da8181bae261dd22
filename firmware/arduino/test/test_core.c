/*
 * test_core.c - host unit tests of the framing and the safety state machine (src/).
 *
 * Built with ASan and UBSan by `make test`; prints one line per failed check and a
 * closing "N passed, N failed" line; exits non-zero if any check failed.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../config.h"
#include "../protocol.h"
#include "../src/crc16.h"
#include "../src/frame.h"
#include "../src/safety.h"

static int n_passed, n_failed;

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (cond) {                                                                  \
            n_passed++;                                                              \
        } else {                                                                     \
            n_failed++;                                                              \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);                   \
        }                                                                            \
    } while (0)

/* ---- a fake transport collecting what the board sends ------------------------- */

#define MAX_OUT 256
typedef struct {
    frame_parser_t parser;
    frame_t frames[MAX_OUT];
    int n;
    int tx_full; /* refuse droppable frames, as a full UART buffer would */
} sink_t;

static int sink_emit(void *ctx, const uint8_t *bytes, uint8_t n, uint8_t droppable)
{
    sink_t *s = (sink_t *)ctx;
    if (droppable && s->tx_full)
        return 0;
    for (uint8_t i = 0; i < n; i++) {
        frame_parser_push(&s->parser, bytes[i]);
        frame_t f;
        while (frame_parser_next(&s->parser, &f))
            if (s->n < MAX_OUT)
                s->frames[s->n++] = f;
    }
    return 1;
}

static sink_t sink;
static board_t board;
static uint8_t host_seq;
static uint32_t now;

static void boot(uint8_t cause)
{
    memset(&sink, 0, sizeof(sink));
    frame_parser_init(&sink.parser);
    host_seq = 0;
    now = 1000;
    board_init(&board, cause, now, sink_emit, &sink);
}

static void clear_out(void)
{
    sink.n = 0;
}

static const frame_t *last_out(void)
{
    return sink.n ? &sink.frames[sink.n - 1] : NULL;
}

static void send_raw(const uint8_t *bytes, size_t n)
{
    for (size_t i = 0; i < n; i++)
        board_rx_byte(&board, bytes[i], now);
}

static void send_seq(uint8_t seq, uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t buf[PROTO_MAX_FRAME];
    size_t n = frame_encode(buf, sizeof(buf), seq, type, payload, len);
    send_raw(buf, n);
}

static void send_frame(uint8_t type, const uint8_t *payload, uint8_t len)
{
    send_seq(++host_seq, type, payload, len);
}

static void claw_payload(uint8_t *p, uint8_t claw, uint8_t action, uint16_t cmd_id, uint32_t deadline)
{
    p[0] = claw;
    p[1] = action;
    p[2] = (uint8_t)(cmd_id & 0xFF);
    p[3] = (uint8_t)(cmd_id >> 8);
    for (int i = 0; i < 4; i++)
        p[4 + i] = (uint8_t)(deadline >> (8 * i));
}

static void send_claw(uint8_t claw, uint8_t action, uint16_t cmd_id, uint32_t deadline)
{
    uint8_t p[LEN_CLAW];
    claw_payload(p, claw, action, cmd_id, deadline);
    send_frame(MSG_CLAW, p, LEN_CLAW);
}

static void hello(uint8_t version)
{
    host_seq = 17; /* any start value: HELLO sets the sequence */
    send_seq(host_seq, MSG_HOST_HELLO, &version, 1);
}

static void heartbeat(void)
{
    send_frame(MSG_HEARTBEAT, NULL, 0);
}

static void arm(void)
{
    send_frame(MSG_ARM, NULL, 0);
}

static void session_armed(void)
{
    boot(RESET_POWER_ON);
    hello(PROTO_VERSION);
    heartbeat();
    arm();
    clear_out();
}

static uint16_t u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

static int is_ack(const frame_t *f, uint8_t type, uint8_t ref_type, uint16_t cmd_id, uint8_t reason)
{
    return f && f->type == type && f->len == LEN_ACK && f->payload[0] == ref_type &&
           u16(f->payload + 2) == cmd_id && f->payload[4] == reason;
}

/* ---- tests ---------------------------------------------------------------------- */

static void test_crc(void)
{
    const uint8_t check[] = "123456789";
    CHECK(crc16(check, 9) == 0x29B1);
    CHECK(crc16(check, 0) == PROTO_CRC_INIT);
}

static void test_frame_roundtrip_and_resync(void)
{
    uint8_t payload[PROTO_MAX_PAYLOAD];
    for (int i = 0; i < PROTO_MAX_PAYLOAD; i++)
        payload[i] = (uint8_t)(i * 7 + 1);
    uint8_t buf[3 * PROTO_MAX_FRAME];
    size_t n = frame_encode(buf, sizeof(buf), 9, 0x42, payload, PROTO_MAX_PAYLOAD);
    CHECK(n == PROTO_MAX_FRAME);
    CHECK(frame_encode(buf, PROTO_MAX_FRAME - 1, 9, 0x42, payload, PROTO_MAX_PAYLOAD) == 0);
    CHECK(frame_encode(buf, sizeof(buf), 9, 0x42, payload, PROTO_MAX_PAYLOAD + 1) == 0);

    frame_parser_t p;
    frame_t f;
    frame_parser_init(&p);
    /* garbage, then a frame */
    uint8_t stream[64] = {0x00, 0x13, PROTO_START_BYTE, 200 /* oversized LEN */, 0x77};
    size_t k = 5;
    k += frame_encode(stream + k, sizeof(stream) - k, 3, 0x10, payload, 2);
    int got = 0;
    for (size_t i = 0; i < k; i++) {
        frame_parser_push(&p, stream[i]);
        while (frame_parser_next(&p, &f)) {
            got++;
            CHECK(f.seq == 3 && f.type == 0x10 && f.len == 2 && f.payload[1] == payload[1]);
        }
    }
    CHECK(got == 1);
    CHECK(p.n_bad_frames == 1);    /* the oversized LEN */
    CHECK(p.n_dropped_bytes == 4); /* 0x00 0x13, then 200 and 0x77 after the bad START */

    /* a corrupted CRC is counted; a valid frame hidden in its body is still found */
    frame_parser_init(&p);
    uint8_t inner[16];
    size_t ni = frame_encode(inner, sizeof(inner), 5, 0x11, NULL, 0);
    uint8_t outer[PROTO_MAX_FRAME];
    uint8_t body[20] = {0};
    memcpy(body + 3, inner, ni);
    size_t no = frame_encode(outer, sizeof(outer), 1, 0x22, body, 20);
    outer[no - 1] ^= 0xFF;
    got = 0;
    for (size_t i = 0; i < no; i++) {
        frame_parser_push(&p, outer[i]);
        while (frame_parser_next(&p, &f)) {
            got++;
            CHECK(f.seq == 5 && f.type == 0x11 && f.len == 0);
        }
    }
    CHECK(got == 1);
    CHECK(p.n_bad_frames == 1);
}

static void test_boot_banner(void)
{
    boot(RESET_EXTERNAL);
    const frame_t *f = last_out();
    CHECK(sink.n == 1);
    CHECK(f && f->type == MSG_HELLO && f->len == LEN_HELLO);
    CHECK(f && f->payload[0] == PROTO_VERSION && f->payload[1] == FW_VERSION_MAJOR);
    CHECK(f && f->payload[4] == RESET_EXTERNAL);
    CHECK(f && f->payload[5] == 0 && f->payload[6] == 0); /* no session, no alarm */
    CHECK(f && u16(f->payload + 10) == HEARTBEAT_TIMEOUT_MS && u16(f->payload + 12) == CLAW_HOLD_MS);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED && board.claw[CLAW_LEFT] == CLAW_CLOSED);
    CHECK(!board.armed && !board.session);

    boot(RESET_WATCHDOG);
    f = last_out();
    CHECK(f && f->payload[4] == RESET_WATCHDOG && f->payload[6] == ALARM_WATCHDOG);
}

static void test_no_session_refuses_everything(void)
{
    boot(RESET_POWER_ON);
    clear_out();
    send_claw(CLAW_RIGHT, ACTION_OPEN, 5, now + 100);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 5, REASON_NO_SESSION));
    heartbeat();
    CHECK(last_out()->type == MSG_ERROR && last_out()->payload[0] == REASON_NO_SESSION);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED);
    CHECK(board.n_rejected == 2);
}

static void test_handshake_arm_open_hold(void)
{
    boot(RESET_POWER_ON);
    clear_out();
    hello(PROTO_VERSION);
    CHECK(last_out()->type == MSG_HELLO && (last_out()->payload[5] & FLAG_SESSION));
    arm();
    CHECK(is_ack(last_out(), MSG_NACK, MSG_ARM, 0, REASON_NO_HEARTBEAT));
    heartbeat();
    CHECK(last_out()->type == MSG_STATUS && (last_out()->payload[4] & FLAG_HEARTBEAT));
    send_claw(CLAW_RIGHT, ACTION_OPEN, 7, now + 50);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 7, REASON_NOT_ARMED));
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED);
    arm();
    CHECK(is_ack(last_out(), MSG_ACK, MSG_ARM, 0, REASON_OK));
    send_claw(CLAW_RIGHT, ACTION_OPEN, 8, now + 50);
    CHECK(is_ack(last_out(), MSG_ACK, MSG_CLAW, 8, REASON_OK));
    CHECK(board.claw[CLAW_RIGHT] == CLAW_OPEN && board.claw[CLAW_LEFT] == CLAW_CLOSED);

    /* keep the link alive; the claw closes by itself after the hold time */
    uint32_t opened = now;
    clear_out();
    while (now - opened < CLAW_HOLD_MS - 1) {
        now += 1;
        if ((now - opened) % 100 == 0)
            heartbeat();
        board_tick(&board, now);
    }
    CHECK(board.claw[CLAW_RIGHT] == CLAW_OPEN);
    now += 1;
    board_tick(&board, now);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED);
    CHECK(last_out()->type == MSG_STATUS && last_out()->payload[5] == CLAW_CLOSED);
    CHECK(board.armed);
}

static void test_reopen_does_not_extend_hold(void)
{
    session_armed();
    send_claw(CLAW_LEFT, ACTION_OPEN, 1, now + 50);
    uint32_t opened = now;
    now += 100;
    heartbeat();
    send_claw(CLAW_LEFT, ACTION_OPEN, 2, now + 50);
    CHECK(is_ack(last_out(), MSG_ACK, MSG_CLAW, 2, REASON_OK));
    CHECK(board.claw_opened_ms[CLAW_LEFT] == opened);
}

static void test_heartbeat_timeout_latches(void)
{
    session_armed();
    send_claw(CLAW_LEFT, ACTION_OPEN, 3, now + 50);
    CHECK(board.claw[CLAW_LEFT] == CLAW_OPEN);
    uint32_t last_hb = now;
    now = last_hb + HEARTBEAT_LAPSE_MS - 1;
    board_tick(&board, now);
    CHECK(board.claw[CLAW_LEFT] == CLAW_OPEN && board.armed);
    clear_out();
    now = last_hb + HEARTBEAT_LAPSE_MS;
    board_tick(&board, now);
    CHECK(board.claw[CLAW_LEFT] == CLAW_CLOSED && !board.armed);
    CHECK(board.alarms == ALARM_LINK_LOST);
    CHECK(sink.n == 1 && last_out()->type == MSG_ALARM && last_out()->payload[0] == ALARM_LINK_LOST);

    /* the alarm stays latched while heartbeats come back, until ARM */
    heartbeat();
    CHECK(last_out()->type == MSG_STATUS && last_out()->payload[7] == ALARM_LINK_LOST);
    send_claw(CLAW_LEFT, ACTION_OPEN, 4, now + 50);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 4, REASON_NOT_ARMED));
    arm();
    CHECK(is_ack(last_out(), MSG_ACK, MSG_ARM, 0, REASON_OK));
    CHECK(board.alarms == 0);
}

static void test_replay_and_sequence_window(void)
{
    session_armed();
    uint8_t p[LEN_CLAW];
    claw_payload(p, CLAW_RIGHT, ACTION_OPEN, 9, now + 1000);
    uint8_t frame[PROTO_MAX_FRAME];
    size_t n = frame_encode(frame, sizeof(frame), ++host_seq, MSG_CLAW, p, LEN_CLAW);
    send_raw(frame, n);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_OPEN);
    send_frame(MSG_DISARM, NULL, 0);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED);
    heartbeat();
    arm();
    uint16_t rejected = board.n_rejected;
    send_raw(frame, n); /* replay of the old OPEN */
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 9, REASON_OUT_OF_SEQUENCE));
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED);
    CHECK(board.n_rejected == rejected + 1);
    /* a gap within the window is accepted (lost frames), beyond it refused */
    host_seq = (uint8_t)(host_seq + PROTO_SEQ_WINDOW - 1); /* the next SEQ is WINDOW ahead */
    heartbeat();
    CHECK(last_out()->type == MSG_STATUS);
    host_seq = (uint8_t)(host_seq + PROTO_SEQ_WINDOW);
    heartbeat();
    CHECK(last_out()->type == MSG_ERROR && last_out()->payload[0] == REASON_OUT_OF_SEQUENCE);
}

static void test_expired_and_bad_arguments(void)
{
    session_armed();
    send_claw(CLAW_RIGHT, ACTION_OPEN, 10, now - 1);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 10, REASON_EXPIRED));
    send_claw(CLAW_RIGHT, 2, 11, now + 10);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 11, REASON_BAD_ARGUMENT));
    send_claw(2, ACTION_OPEN, 12, now + 10);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 12, REASON_BAD_ARGUMENT));
    uint8_t p[PROTO_MAX_PAYLOAD] = {0};
    send_frame(MSG_CLAW, p, LEN_CLAW + 1);
    CHECK(is_ack(last_out(), MSG_NACK, MSG_CLAW, 0, REASON_BAD_LENGTH));
    send_frame(0x55, NULL, 0);
    CHECK(last_out()->type == MSG_ERROR && last_out()->payload[0] == REASON_UNKNOWN_TYPE);
    send_frame(MSG_STATUS, p, LEN_STATUS); /* a board->host type sent to the board */
    CHECK(last_out()->type == MSG_ERROR && last_out()->payload[0] == REASON_UNKNOWN_TYPE);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED && board.claw[CLAW_LEFT] == CLAW_CLOSED);
    /* close is always allowed, even when disarmed */
    send_frame(MSG_DISARM, NULL, 0);
    send_claw(CLAW_LEFT, ACTION_CLOSE, 13, 0);
    CHECK(is_ack(last_out(), MSG_ACK, MSG_CLAW, 13, REASON_OK));
}

static void test_version_mismatch(void)
{
    boot(RESET_POWER_ON);
    clear_out();
    hello(PROTO_VERSION + 1);
    CHECK(last_out()->type == MSG_HELLO && last_out()->payload[0] == PROTO_VERSION);
    CHECK(!(last_out()->payload[5] & FLAG_SESSION));
    heartbeat();
    CHECK(last_out()->type == MSG_ERROR && last_out()->payload[0] == REASON_NO_SESSION);
}

static void test_new_hello_closes_and_disarms(void)
{
    session_armed();
    send_claw(CLAW_RIGHT, ACTION_OPEN, 1, now + 50);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_OPEN);
    hello(PROTO_VERSION);
    CHECK(board.claw[CLAW_RIGHT] == CLAW_CLOSED && !board.armed && !board.hb_fresh);
}

static void imu_next(int ok, const int16_t raw[6])
{
    now += IMU_PERIOD_MS;
    board_imu_result(&board, now, now * 1000u, ok, raw);
}

static void test_imu_health_and_stream(void)
{
    boot(RESET_POWER_ON);
    clear_out();
    int16_t raw[6] = {100, -200, 8192, 1, 2, 3};
    board_imu_result(&board, now, now * 1000u, 1, raw);
    CHECK(sink.n == 2 && sink.frames[0].type == MSG_STATUS && sink.frames[0].payload[8] == IMU_OK);
    CHECK(sink.frames[1].type == MSG_IMU && u16(sink.frames[1].payload + 12) == 8192);
    CHECK((int16_t)u16(sink.frames[1].payload + 10) == -200);
    /* identical readings: stuck after IMU_STUCK_SAMPLES, and not streamed any more */
    clear_out();
    for (int i = 1; i < IMU_STUCK_SAMPLES; i++)
        imu_next(1, raw);
    CHECK(board.imu_health == IMU_STUCK);
    CHECK(sink.n == IMU_STUCK_SAMPLES - 1); /* 48 samples, then the STATUS */
    CHECK(last_out()->type == MSG_STATUS && last_out()->payload[8] == IMU_STUCK);
    raw[0]++;
    imu_next(1, raw);
    CHECK(board.imu_health == IMU_OK);
    /* failed reads: absent after IMU_FAIL_LIMIT, nothing streamed */
    clear_out();
    for (int i = 0; i < IMU_FAIL_LIMIT - 1; i++)
        imu_next(0, raw);
    CHECK(board.imu_health == IMU_OK && sink.n == 0);
    imu_next(0, raw);
    CHECK(board.imu_health == IMU_ABSENT && sink.n == 1 && last_out()->payload[8] == IMU_ABSENT);
    /* a full transmit buffer drops samples, counted, with a counter gap */
    uint32_t counter = board.imu_counter;
    sink.tx_full = 1;
    raw[1]++;
    imu_next(1, raw);
    CHECK(board.n_tx_dropped == 1 && board.imu_counter == counter + 1);
}

static void test_counters_saturate(void)
{
    boot(RESET_POWER_ON);
    for (long i = 0; i < 70000; i++)
        board_rx_byte(&board, 0x00, now);
    CHECK(board.parser.n_dropped_bytes == 0xFFFF);
}

int main(void)
{
    test_crc();
    test_frame_roundtrip_and_resync();
    test_boot_banner();
    test_no_session_refuses_everything();
    test_handshake_arm_open_hold();
    test_reopen_does_not_extend_hold();
    test_heartbeat_timeout_latches();
    test_replay_and_sequence_window();
    test_expired_and_bad_arguments();
    test_version_mismatch();
    test_new_hello_closes_and_disarms();
    test_imu_health_and_stream();
    test_counters_saturate();
    printf("core tests: %d passed, %d failed\n", n_passed, n_failed);
    return n_failed ? EXIT_FAILURE : EXIT_SUCCESS;
}
