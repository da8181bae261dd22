/* system.h - reset cause and watchdog. */
#ifndef GESTURE_SYSTEM_H
#define GESTURE_SYSTEM_H

#include <stdint.h>

/* RESET_* code for the reset that started this run (read from MCUSR before main). */
uint8_t system_reset_cause(void);

/* Enable the watchdog (WATCHDOG_TIMEOUT_MS); a loop that stops kicking it resets the board. */
void system_watchdog_start(void);
void system_watchdog_kick(void);

#endif
