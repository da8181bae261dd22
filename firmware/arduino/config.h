/*
 * config.h - every tunable of the board firmware, with units in the names.
 *
 * Included by the AVR sketch and by the host-testable core (src/), so it includes
 * nothing.  The values the host must agree with (timings, IMU ranges) are sent in the
 * HELLO banner; agent/board/virtual_board.py mirrors the behavioural ones and a test
 * parses this file to keep them equal.
 */
#ifndef GESTURE_CONFIG_H
#define GESTURE_CONFIG_H

/* Firmware version, reported in the HELLO banner. */
#define FW_VERSION_MAJOR 1
#define FW_VERSION_MINOR 0
#define FW_VERSION_PATCH 0

/* Host link. */
#define SERIAL_BAUD 115200

/* Claws: two hobby servos on Timer1 (OC1A = pin 9, OC1B = pin 10), 50 Hz. */
#define RIGHT_CLAW_PIN 9
#define LEFT_CLAW_PIN 10
#define SERVO_PERIOD_US 20000
#define CLAW_CLOSED_PULSE_US 1000
#define CLAW_OPEN_PULSE_US 2000
#define CLAW_HOLD_MS 1500 /* an opened claw closes again by itself after this long */

/* IMU: MPU-6050 on I2C (A4 = SDA, A5 = SCL). */
#define IMU_I2C_ADDRESS 0x68
#define IMU_I2C_CLOCK_HZ 400000
#define IMU_I2C_TIMEOUT_US 3000  /* a stuck bus aborts the transfer instead of hanging the loop */
#define IMU_PERIOD_MS 10         /* 100 Hz */
#define IMU_ACCEL_FS_SEL 1       /* 0..3 = +-2, 4, 8, 16 g; 1 matches the cell config's 4 g */
#define IMU_GYRO_FS_SEL 1        /* 0..3 = +-250, 500, 1000, 2000 deg/s; 1 = 500 deg/s */
#define IMU_DLPF_CFG 3           /* 44 Hz accel / 42 Hz gyro bandwidth, 1 kHz internal rate */
#define IMU_FAIL_LIMIT 3         /* consecutive failed reads before the sensor is reported absent */
#define IMU_STUCK_SAMPLES 50     /* identical readings in a row before it is reported stuck (0.5 s) */
#define IMU_RETRY_MS 1000        /* an absent sensor is probed again this often */

/* Watchdog: far longer than any loop iteration (FAILSAFE_LOOP_MS below at the worst). */
#define WATCHDOG_TIMEOUT_MS 250

/*
 * Heartbeat fail-safe.  HEARTBEAT_TIMEOUT_MS is the guarantee (and what HELLO reports):
 * both claws are closed - the first closed-width pulse has ended on both servo pins -
 * within this long of the first byte of the host's last valid heartbeat reaching the
 * UART.  The core acts on a shorter lapse, HEARTBEAT_LAPSE_MS, because between that byte
 * and that pulse there is more than the lapse itself; each latency below is a worst case,
 * in whole ms (docs/firmware.md, "Heartbeat fail-safe"):
 */
#define HEARTBEAT_TIMEOUT_MS 300
/* The 6-byte HEARTBEAT frame on the wire, 0.52 ms at 115200 baud. */
#define FAILSAFE_FRAME_MS 1
/* One loop iteration, counted twice: the heartbeat's bytes wait up to one in the receive
 * buffer before link_poll() stamps them, and a due lapse waits up to one for the next
 * board_tick().  Its worst is an IMU transfer that ends on the I2C timeout after a wait
 * that did not (2 x IMU_I2C_TIMEOUT_US), plus one reply of PROTO_MAX_FRAME bytes waiting
 * for room in the transmit buffer (3.3 ms); IMU frames never wait, they are dropped. */
#define FAILSAFE_LOOP_MS 10
/* millis() lags the true time by 0 to 2.03 ms (Timer0 overflows every 1.024 ms and the
 * fraction is caught up in whole ms), so an interval timed with it runs up to 2.03 ms long. */
#define FAILSAFE_MILLIS_MS 3
/* A new width is latched by Timer1 at the next period start (SERVO_PERIOD_US), and the
 * closed pulse is told from an open one only when it ends (CLAW_CLOSED_PULSE_US). */
#define FAILSAFE_SERVO_MS ((SERVO_PERIOD_US + CLAW_CLOSED_PULSE_US + 999) / 1000)
#define FAILSAFE_LATENCY_MAX_MS \
    (FAILSAFE_FRAME_MS + 2 * FAILSAFE_LOOP_MS + FAILSAFE_MILLIS_MS + FAILSAFE_SERVO_MS)
/* No valid heartbeat for this long (by millis()): claws close, LINK_LOST latches.  It is
 * HEARTBEAT_TIMEOUT_MS - FAILSAFE_LATENCY_MAX_MS, written out so tools can read it; the
 * host must send heartbeats at most every HEARTBEAT_LAPSE_MS / 2 (one may be lost). */
#define HEARTBEAT_LAPSE_MS 255

#if HEARTBEAT_LAPSE_MS + FAILSAFE_LATENCY_MAX_MS > HEARTBEAT_TIMEOUT_MS
#error "HEARTBEAT_LAPSE_MS plus the worst-case latency exceeds the guaranteed HEARTBEAT_TIMEOUT_MS"
#endif
/* + 4: the reply's 3.3 ms and the rest of the iteration (well under 1 ms), rounded up. */
#if 2 * IMU_I2C_TIMEOUT_US / 1000 + 4 > FAILSAFE_LOOP_MS
#error "FAILSAFE_LOOP_MS must cover two I2C timeouts and a reply waiting for the transmit buffer"
#endif

#endif /* GESTURE_CONFIG_H */
