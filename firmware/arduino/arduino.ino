/*
 * arduino.ino - claw and screwgun-IMU board of the gesture-agent cell (Arduino Uno).
 *
 * Only setup() and loop() live here.  The protocol and safety logic is plain C in
 * src/ (tested and fuzzed on the host); the hardware is in claws, imu, link, system.
 * Pins, rates and times are in config.h, wire codes in protocol.h.
 */
#include "config.h"
#include "claws.h"
#include "imu.h"
#include "link.h"
#include "src/safety.h"
#include "system.h"

static board_t board;
static uint32_t next_imu_ms;
static uint32_t last_imu_init_ms;

void setup()
{
    /* Claws first: from here on the servos are held closed whatever happens next. */
    claws_init();
    link_init();
    board_init(&board, system_reset_cause(), millis(), link_emit, 0);
    imu_init();
    last_imu_init_ms = millis();
    next_imu_ms = millis();
    system_watchdog_start();
}

void loop()
{
    link_poll(&board);
    /* A lapse the core found while taking bytes reaches the servos before the IMU step. */
    claws_apply(board.claw);

    uint32_t now_ms = millis();
    if ((int32_t)(now_ms - next_imu_ms) >= 0) {
        next_imu_ms += IMU_PERIOD_MS;
        /* After a stall, restart the schedule instead of bursting to catch up. */
        if ((int32_t)(now_ms - next_imu_ms) >= 0)
            next_imu_ms = now_ms + IMU_PERIOD_MS;
        /* An absent or stuck sensor may have been re-plugged (and so be asleep): probe it.
         * A probe takes this period's place, so that one iteration holds at most one I2C
         * transfer that runs into the timeout (the fail-safe budget, FAILSAFE_LOOP_MS). */
        if ((board.imu_health == IMU_ABSENT || board.imu_health == IMU_STUCK) &&
            (uint32_t)(now_ms - last_imu_init_ms) >= IMU_RETRY_MS) {
            last_imu_init_ms = now_ms;
            imu_init();
        } else {
            int16_t raw[6];
            uint32_t now_us = micros();
            int ok = imu_read(raw);
            board_imu_result(&board, millis(), now_us, ok, raw);
        }
    }

    board_tick(&board, millis());
    claws_apply(board.claw);
    system_watchdog_kick();
}
