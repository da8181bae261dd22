/* claws.h - the two claw servos on Timer1 hardware PWM (pins 9 and 10, 50 Hz). */
#ifndef GESTURE_CLAWS_H
#define GESTURE_CLAWS_H

#include <stdint.h>

/* Start the PWM with both claws closed. */
void claws_init(void);

/* Drive each servo to the position in claw[] (CLAW_CLOSED / CLAW_OPEN, index CLAW_RIGHT/LEFT). */
void claws_apply(const uint8_t claw[2]);

#endif
