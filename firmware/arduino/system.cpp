/* system.cpp - see system.h. */
#include "system.h"

#include <avr/io.h>
#include <avr/wdt.h>

#include "config.h"
#include "protocol.h"

static uint8_t mcusr_at_boot __attribute__((section(".noinit")));

/* Runs from .init3, before the C runtime clears .bss and before main(): saves and clears
 * the reset flags and stops a watchdog left running by the previous run, which would
 * otherwise reset the board again in the middle of setup(). */
extern "C" void system_capture_reset_flags(void) __attribute__((naked, used, section(".init3")));
extern "C" void system_capture_reset_flags(void)
{
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

uint8_t system_reset_cause(void)
{
    /* Several flags may be set at once; the most telling one wins. */
    if (mcusr_at_boot & _BV(WDRF))
        return RESET_WATCHDOG;
    if (mcusr_at_boot & _BV(PORF)) /* BORF is often set with it at power-up */
        return RESET_POWER_ON;
    if (mcusr_at_boot & _BV(BORF))
        return RESET_BROWN_OUT;
    if (mcusr_at_boot & _BV(EXTRF))
        return RESET_EXTERNAL;
    return RESET_UNKNOWN;
}

#if WATCHDOG_TIMEOUT_MS == 250
#define WDTO WDTO_250MS
#elif WATCHDOG_TIMEOUT_MS == 500
#define WDTO WDTO_500MS
#elif WATCHDOG_TIMEOUT_MS == 1000
#define WDTO WDTO_1S
#else
#error "WATCHDOG_TIMEOUT_MS must be 250, 500 or 1000"
#endif

void system_watchdog_start(void)
{
    wdt_enable(WDTO);
}

void system_watchdog_kick(void)
{
    wdt_reset();
}
