/*
 * claws.cpp - Timer1 in fast PWM mode 14 (TOP = ICR1), prescaler 8: one tick is 0.5 us
 * at 16 MHz and a 20 ms period is 40000 ticks.  OC1A (PB1, pin 9) is the right claw,
 * OC1B (PB2, pin 10) the left one.  OCR1x are double-buffered by the hardware, so a new
 * width starts cleanly at the next period.
 */
#include "claws.h"

#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"
#include "protocol.h"

#if RIGHT_CLAW_PIN != 9 || LEFT_CLAW_PIN != 10
#error "the claws must be on OC1A (pin 9) and OC1B (pin 10)"
#endif

#define TICKS_PER_US (F_CPU / 8 / 1000000UL)

static uint16_t ticks(uint16_t pulse_us)
{
    return (uint16_t)(pulse_us * TICKS_PER_US);
}

static uint16_t width(uint8_t state)
{
    return ticks(state == CLAW_OPEN ? CLAW_OPEN_PULSE_US : CLAW_CLOSED_PULSE_US);
}

void claws_init(void)
{
    TCCR1A = 0;
    TCCR1B = 0;
    TCNT1 = 0;
    ICR1 = (uint16_t)(ticks(SERVO_PERIOD_US) - 1);
    OCR1A = ticks(CLAW_CLOSED_PULSE_US);
    OCR1B = ticks(CLAW_CLOSED_PULSE_US);
    /* Non-inverting output on both channels, WGM13:0 = 14. */
    TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);
    TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS11);
    DDRB |= _BV(DDB1) | _BV(DDB2);
}

void claws_apply(const uint8_t claw[2])
{
    uint16_t right = width(claw[CLAW_RIGHT]);
    uint16_t left = width(claw[CLAW_LEFT]);
    /* 16-bit register writes go through the shared TEMP byte: keep them atomic. */
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (OCR1A != right)
            OCR1A = right;
        if (OCR1B != left)
            OCR1B = left;
    }
}
