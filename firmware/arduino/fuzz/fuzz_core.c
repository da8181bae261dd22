/*
 * fuzz_core.c - libFuzzer target for the framing and safety core.
 *
 * The input is a program of two-byte operations: raw bytes to the board, valid frames
 * (so the fuzzer reaches the armed states), replays, time steps, IMU results and
 * resets.  After every operation the safety properties are checked with code that does
 * not reuse the core's own logic (its own CRC, its own frame scan):
 *   - a claw is open only while the board is armed with a fresh heartbeat and a session;
 *   - a claw opens only during a byte that completes a CRC-valid, unexpired CLAW OPEN
 *     for that claw, answered by an ACK sent after the ARM was acknowledged and before
 *     any reply that says the board was disarmed;
 *   - no claw stays open CLAW_HOLD_MS or longer;
 *   - no claw stays open HEARTBEAT_LAPSE_MS or longer after the last accepted heartbeat
 *     (every entry point applies the lapse first, whatever the caller's polling);
 *   - every byte the board sends parses as frames (no garbage on the wire).
 * A violation calls abort(), which libFuzzer reports as a crash.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../config.h"
#include "../protocol.h"
#include "../src/frame.h"
#include "../src/safety.h"

#define REQUIRE(cond)                                                          \
    do {                                                                       \
        if (!(cond)) {                                                         \
            fprintf(stderr, "property violated: %s (line %d)\n", #cond, __LINE__); \
            abort();                                                           \
        }                                                                      \
    } while (0)

/* Table-driven CRC-16/CCITT-FALSE, independent of src/crc16.c. */
static uint16_t crc_table[256];

static void crc_table_init(void)
{
    for (int i = 0; i < 256; i++) {
        uint16_t c = (uint16_t)(i << 8);
        for (int k = 0; k < 8; k++)
            c = (uint16_t)((c & 0x8000) ? (c << 1) ^ 0x1021 : (c << 1));
        crc_table[i] = c;
    }
}

static uint16_t ref_crc(const uint8_t *d, size_t n)
{
    uint16_t c = 0xFFFF;
    for (size_t i = 0; i < n; i++)
        c = (uint16_t)((c << 8) ^ crc_table[((c >> 8) ^ d[i]) & 0xFF]);
    return c;
}

typedef struct {
    frame_parser_t parser;
    /* Seen from the board's replies: ARM acknowledged and not disarmed since.  Bytes
     * held behind a garbage START are processed late and together, so ARM and OPEN can
     * both complete during one operation: judge by the order of the replies. */
    uint8_t armed_seen;
    uint8_t open_ack_while_armed; /* ACK(CLAW, OK) sent while armed_seen, this operation */
    uint32_t n_frames;
} sink_t;

static int sink_emit(void *ctx, const uint8_t *bytes, uint8_t n, uint8_t droppable)
{
    sink_t *s = (sink_t *)ctx;
    if (droppable && (bytes[2] & 7) == 0)
        return 0; /* pretend the transmit buffer is full now and then */
    for (uint8_t i = 0; i < n; i++) {
        frame_t f;
        frame_parser_push(&s->parser, bytes[i]);
        while (frame_parser_next(&s->parser, &f)) {
            s->n_frames++;
            if (f.type == MSG_ACK && f.payload[0] == MSG_ARM)
                s->armed_seen = 1;
            if ((f.type == MSG_ACK && f.payload[0] == MSG_DISARM) || f.type == MSG_HELLO ||
                f.type == MSG_ALARM)
                s->armed_seen = 0;
            if (f.type == MSG_STATUS && !(f.payload[4] & FLAG_ARMED))
                s->armed_seen = 0;
            if (f.type == MSG_ACK && f.payload[0] == MSG_CLAW && s->armed_seen)
                s->open_ack_while_armed = 1;
        }
    }
    REQUIRE(s->parser.n_bad_frames == 0 && s->parser.n_dropped_bytes == 0);
    return 1;
}

#define HISTORY 128 /* a power of two: ring buffer of the last bytes sent to the board */
static uint8_t history[HISTORY];
static size_t n_history; /* total bytes sent; the newest is history[(n_history - 1) % HISTORY] */

static void remember(uint8_t byte)
{
    history[n_history++ % HISTORY] = byte;
}

/* Is there, among the last bytes sent, a CRC-valid CLAW OPEN for `claw`, unexpired at now? */
static int saw_valid_open(uint8_t claw, uint32_t now)
{
    enum { FLEN = PROTO_HEADER_LEN + LEN_CLAW + PROTO_CRC_LEN };
    size_t avail = n_history < HISTORY ? n_history : HISTORY;
    for (size_t start = n_history - avail; start + FLEN <= n_history; start++) {
        uint8_t f[FLEN];
        for (size_t k = 0; k < FLEN; k++)
            f[k] = history[(start + k) % HISTORY];
        if (f[0] != PROTO_START_BYTE || f[1] != LEN_CLAW || f[3] != MSG_CLAW)
            continue;
        uint16_t crc = ref_crc(f + 1, 3 + LEN_CLAW);
        if (f[FLEN - 2] != (crc >> 8) || f[FLEN - 1] != (crc & 0xFF))
            continue;
        const uint8_t *p = f + PROTO_HEADER_LEN;
        uint32_t deadline = (uint32_t)p[4] | ((uint32_t)p[5] << 8) | ((uint32_t)p[6] << 16) |
                            ((uint32_t)p[7] << 24);
        if (p[0] == claw && p[1] == ACTION_OPEN && (int32_t)(deadline - now) >= 0)
            return 1;
    }
    return 0;
}

static board_t board;
static sink_t sink;
static uint32_t now;
static uint8_t host_seq;

static void rx(uint8_t byte)
{
    remember(byte);
    board_rx_byte(&board, byte, now);
}

static void send_valid(uint8_t arg)
{
    uint8_t payload[LEN_CLAW] = {0};
    uint8_t type, len = 0;
    uint32_t deadline = now + (uint32_t)((arg >> 3) & 0x0F) * 10u - 20u;
    switch (arg & 7) {
    case 0:
        type = MSG_HOST_HELLO;
        payload[0] = (arg & 0x40) ? (uint8_t)(PROTO_VERSION + 1) : PROTO_VERSION;
        len = LEN_HOST_HELLO;
        break;
    case 1: type = MSG_HEARTBEAT; break;
    case 2: type = MSG_ARM; break;
    case 3: type = MSG_DISARM; break;
    case 4:
    case 5:
    case 6:
        type = MSG_CLAW;
        payload[0] = (uint8_t)((arg & 7) == 5 ? CLAW_LEFT : CLAW_RIGHT);
        payload[1] = (uint8_t)((arg & 7) == 6 ? ACTION_CLOSE : ACTION_OPEN);
        payload[2] = arg;
        for (int i = 0; i < 4; i++)
            payload[4 + i] = (uint8_t)(deadline >> (8 * i));
        len = LEN_CLAW;
        break;
    default: type = MSG_STATUS_REQ; break;
    }
    /* bit 7: replay the previous sequence number instead of advancing */
    uint8_t seq = (arg & 0x80) ? host_seq : ++host_seq;
    uint8_t buf[PROTO_MAX_FRAME];
    size_t n = frame_encode(buf, sizeof(buf), seq, type, payload, len);
    for (size_t i = 0; i < n; i++)
        rx(buf[i]);
}

static void check_invariants(const uint8_t claws_before[CLAW_COUNT], int was_rx)
{
    for (uint8_t c = 0; c < CLAW_COUNT; c++) {
        if (board.claw[c] == CLAW_OPEN) {
            REQUIRE(board.armed && board.hb_fresh && board.session);
            REQUIRE((uint32_t)(now - board.claw_opened_ms[c]) < CLAW_HOLD_MS);
            REQUIRE((uint32_t)(now - board.last_hb_ms) < HEARTBEAT_LAPSE_MS);
        }
        if (claws_before[c] == CLAW_CLOSED && board.claw[c] == CLAW_OPEN) {
            REQUIRE(was_rx);
            REQUIRE(saw_valid_open(c, now));
            REQUIRE(sink.open_ack_while_armed);
        }
    }
}

static void start(uint8_t cause)
{
    memset(&sink, 0, sizeof(sink));
    frame_parser_init(&sink.parser);
    board_init(&board, cause, now, sink_emit, &sink);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!crc_table[1])
        crc_table_init();
    now = 0xFFFFF000u; /* close to the 32-bit wrap, so wrapping arithmetic is exercised */
    host_seq = 0;
    n_history = 0;
    start(RESET_POWER_ON);

    for (size_t i = 0; i + 1 < size; i += 2) {
        uint8_t op = data[i], arg = data[i + 1];
        uint8_t claws_before[CLAW_COUNT];
        memcpy(claws_before, board.claw, sizeof(claws_before));
        int was_rx = 0;
        sink.open_ack_while_armed = 0;
        switch (op & 7) {
        case 0:
        case 1:
        case 2:
            rx(arg);
            was_rx = 1;
            break;
        case 3:
            now += arg;
            board_tick(&board, now);
            break;
        case 4: {
            int16_t raw[6] = {(int16_t)(arg & 0xF0), 1, 2, 3, 4, (int16_t)(op >> 3)};
            now += (op >> 6);
            board_imu_result(&board, now, now * 1000u, arg & 1, raw);
            break;
        }
        case 5:
            send_valid(arg);
            was_rx = 1;
            break;
        case 6:
            if (arg == 0xFF) {
                start((uint8_t)(op >> 3) % 5);
                memcpy(claws_before, board.claw, sizeof(claws_before));
            } else {
                now += (uint32_t)arg * 10u;
                board_tick(&board, now);
            }
            break;
        default:
            rx((op & 0x80) ? PROTO_START_BYTE : arg);
            was_rx = 1;
            break;
        }
        check_invariants(claws_before, was_rx);
    }
    return 0;
}
