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
#define HEARTBEAT_TIMEOUT_MS 300 /* no valid heartbeat for this long: claws close, LINK_LOST latches */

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

/* Watchdog: longer than any loop iteration (the worst is an I2C timeout, 3 ms). */
#define WATCHDOG_TIMEOUT_MS 250

#endif /* GESTURE_CONFIG_H */
