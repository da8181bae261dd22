/*
 * protocol.h - the wire protocol between the host agent and the claw/IMU board.
 *
 * Every code of the protocol is defined here and only here.  The Python side
 * (agent/board/protocol.py) mirrors these values and tests/board/test_protocol_header.py
 * parses this file and fails if the two disagree.  Keep one `#define NAME value` per
 * line, values in decimal or 0x hex, so that the parser stays trivial.
 *
 * Frame (docs/protocol.md has the byte tables):
 *
 *   START | LEN | SEQ | TYPE | PAYLOAD (LEN bytes) | CRC_HI | CRC_LO
 *
 * CRC-16/CCITT-FALSE (also called CRC-16/IBM-3740): poly 0x1021, init 0xFFFF, no
 * reflection, no final xor; check value 0x29B1 for "123456789".  It covers LEN, SEQ,
 * TYPE and PAYLOAD and is sent high byte first.  Payload fields are little-endian.
 *
 * This header includes nothing, so it builds for the AVR and for the host.
 */
#ifndef GESTURE_PROTOCOL_H
#define GESTURE_PROTOCOL_H

/* Framing ------------------------------------------------------------------- */
#define PROTO_VERSION 1
#define PROTO_START_BYTE 0xA5
#define PROTO_HEADER_LEN 4 /* START, LEN, SEQ, TYPE */
#define PROTO_CRC_LEN 2
#define PROTO_MAX_PAYLOAD 32
#define PROTO_MAX_FRAME 38 /* PROTO_HEADER_LEN + PROTO_MAX_PAYLOAD + PROTO_CRC_LEN */
#define PROTO_CRC_POLY 0x1021
#define PROTO_CRC_INIT 0xFFFF
/* A host frame is in sequence when (SEQ - last accepted SEQ) mod 256 is in
 * [1, PROTO_SEQ_WINDOW]: lost frames may be skipped, replayed ones are refused. */
#define PROTO_SEQ_WINDOW 64

/* Message types, host -> board ----------------------------------------------- */
#define MSG_HOST_HELLO 0x01 /* start a session; payload: protocol version */
#define MSG_HEARTBEAT 0x02  /* keep the link alive; reply STATUS */
#define MSG_ARM 0x03        /* allow claw opening; clears latched alarms; ACK/NACK */
#define MSG_DISARM 0x04     /* close both claws, refuse OPEN; ACK/NACK */
#define MSG_CLAW 0x05       /* open/close one claw; ACK/NACK */
#define MSG_STATUS_REQ 0x06 /* reply STATUS */

/* Message types, board -> host ----------------------------------------------- */
#define MSG_HELLO 0x81  /* banner after every reset, and the reply to HOST_HELLO */
#define MSG_STATUS 0x82 /* reply to HEARTBEAT/STATUS_REQ, and sent on any change not caused by a command */
#define MSG_ACK 0x83
#define MSG_NACK 0x84
#define MSG_IMU 0x85   /* one IMU sample, unsolicited, 100 Hz while the sensor is healthy */
#define MSG_ERROR 0x86 /* reply to a CRC-valid frame that is not a command and was refused */
#define MSG_ALARM 0x87 /* an alarm has just latched */

/* Payload lengths (exact; any other length is refused with REASON_BAD_LENGTH) - */
#define LEN_HOST_HELLO 1 /* u8 protocol version */
#define LEN_HEARTBEAT 0
#define LEN_ARM 0
#define LEN_DISARM 0
#define LEN_CLAW 8       /* u8 claw, u8 action, u16 cmd_id, u32 deadline_ms (board clock) */
#define LEN_STATUS_REQ 0
#define LEN_HELLO 18     /* versions, reset cause, flags, alarms, IMU ranges, timings, board_ms */
#define LEN_STATUS 18    /* board_ms, flags, claws, alarms, IMU health, reset cause, 4 counters */
#define LEN_ACK 5        /* u8 ref_type, u8 ref_seq, u16 cmd_id, u8 reason */
#define LEN_NACK 5
#define LEN_IMU 20       /* u32 counter, u32 board_us, i16 ax ay az gx gy gz (raw LSB) */
#define LEN_ERROR 3      /* u8 reason, u8 ref_type, u8 ref_seq */
#define LEN_ALARM 2      /* u8 alarm that latched, u8 all latched alarms */

/* Reasons (NACK) and error codes (ERROR): one table ---------------------------- */
#define REASON_OK 0
#define REASON_BAD_LENGTH 1
#define REASON_UNKNOWN_TYPE 2
#define REASON_OUT_OF_SEQUENCE 3
#define REASON_NO_SESSION 4
#define REASON_NOT_ARMED 5
#define REASON_NO_HEARTBEAT 6
#define REASON_VERSION_MISMATCH 7
#define REASON_EXPIRED 8
#define REASON_BAD_ARGUMENT 9

/* Alarms: a bit mask, latched until the host sends ARM --------------------------- */
#define ALARM_LINK_LOST 0x01 /* no valid heartbeat for HEARTBEAT_TIMEOUT_MS */
#define ALARM_WATCHDOG 0x02  /* the board was reset by its watchdog */

/* Status flags -------------------------------------------------------------------- */
#define FLAG_SESSION 0x01   /* a HOST_HELLO with the right protocol version was accepted */
#define FLAG_ARMED 0x02
#define FLAG_HEARTBEAT 0x04 /* a valid heartbeat arrived less than HEARTBEAT_TIMEOUT_MS ago */

/* Claws ------------------------------------------------------------------------- */
#define CLAW_RIGHT 0
#define CLAW_LEFT 1
#define CLAW_COUNT 2
#define ACTION_CLOSE 0
#define ACTION_OPEN 1
#define CLAW_CLOSED 0
#define CLAW_OPEN 1

/* IMU health ---------------------------------------------------------------------- */
#define IMU_UNKNOWN 0 /* not read yet */
#define IMU_OK 1
#define IMU_ABSENT 2  /* no answer on I2C, or WHO_AM_I wrong */
#define IMU_STUCK 3   /* identical readings for IMU_STUCK_SAMPLES samples */

/* Reset causes (from MCUSR) --------------------------------------------------------- */
#define RESET_UNKNOWN 0 /* MCUSR was cleared, e.g. by an old bootloader */
#define RESET_POWER_ON 1
#define RESET_EXTERNAL 2
#define RESET_BROWN_OUT 3
#define RESET_WATCHDOG 4

#endif /* GESTURE_PROTOCOL_H */
