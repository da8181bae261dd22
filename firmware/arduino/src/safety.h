/*
 * safety.h - the board's protocol and safety state machine, with no hardware in it.
 *
 * Bytes from the host, the time, and IMU read results go in; reply frames come out
 * through the emit callback and the wanted claw positions are read from claw[].  The
 * sketch drives the servos from claw[]; the host tests, the fuzzer and
 * agent/board/virtual_board.py (its Python twin) exercise exactly this code.
 *
 * States: no session -> session (HOST_HELLO with our protocol version) -> armed (ARM
 * while the heartbeat is fresh).  Default-deny: a claw opens only on an in-sequence,
 * unexpired CLAW OPEN while armed with a fresh heartbeat; it closes again after
 * CLAW_HOLD_MS, on DISARM, on a new HELLO, and when the heartbeat lapses (HEARTBEAT_LAPSE_MS,
 * which also latches ALARM_LINK_LOST until the next ARM).  Every CRC-valid host frame gets exactly
 * one reply.  Each entry point first applies the time-outs due at `now_ms`, so the
 * result does not depend on how often the caller polls.
 */
#ifndef GESTURE_SAFETY_H
#define GESTURE_SAFETY_H

#include <stdint.h>

#include "../protocol.h"
#include "frame.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Send one encoded frame.  `droppable` frames (IMU samples) may be refused when the
 * transmit buffer is full: return 0 then, and the board counts it in n_tx_dropped. */
typedef int (*board_emit_fn)(void *ctx, const uint8_t *bytes, uint8_t n, uint8_t droppable);

typedef struct board_t {
    frame_parser_t parser;
    board_emit_fn emit;
    void *emit_ctx;

    uint8_t session;     /* HOST_HELLO with the right version accepted since reset */
    uint8_t armed;
    uint8_t hb_fresh;    /* a valid heartbeat arrived less than HEARTBEAT_LAPSE_MS ago */
    uint8_t last_seq;    /* SEQ of the last accepted host frame */
    uint8_t tx_seq;      /* SEQ of the next frame we send */
    uint8_t alarms;      /* ALARM_* bits, latched until ARM */
    uint8_t reset_cause; /* RESET_* */
    uint8_t imu_health;  /* IMU_* */
    uint8_t claw[CLAW_COUNT];            /* CLAW_CLOSED / CLAW_OPEN: what the servos must do */
    uint32_t claw_opened_ms[CLAW_COUNT];
    uint32_t last_hb_ms;
    uint32_t now_ms;     /* time of the latest entry point call */

    uint16_t n_rejected;   /* CRC-valid host frames refused (unknown, bad length, sequence, session) */
    uint16_t n_tx_dropped; /* IMU frames not sent because the transmit buffer was full */

    uint32_t imu_counter;  /* good IMU samples taken since reset (sent or dropped) */
    int16_t imu_last[6];
    uint8_t imu_same;      /* consecutive readings identical to the previous one */
    uint8_t imu_fails;     /* consecutive failed reads */
    uint8_t imu_have_last; /* imu_last holds a reading */
} board_t;

/* Start after a reset: claws closed, disarmed, no session; sends the HELLO banner. */
void board_init(board_t *b, uint8_t reset_cause, uint32_t now_ms, board_emit_fn emit, void *ctx);

/* One byte received from the host at now_ms. */
void board_rx_byte(board_t *b, uint8_t byte, uint32_t now_ms);

/* Apply the time-outs due at now_ms (heartbeat, claw hold). */
void board_tick(board_t *b, uint32_t now_ms);

/* Result of one IMU read at now_ms / now_us: ok = the sensor answered, raw = ax ay az gx gy gz. */
void board_imu_result(board_t *b, uint32_t now_ms, uint32_t now_us, int ok, const int16_t raw[6]);

#ifdef __cplusplus
}
#endif

#endif
