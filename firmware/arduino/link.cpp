/* link.cpp - see link.h. */
#include "link.h"

#include <Arduino.h>

#include "config.h"

void link_init(void)
{
    Serial.begin(SERIAL_BAUD);
}

int link_emit(void *ctx, const uint8_t *bytes, uint8_t n, uint8_t droppable)
{
    (void)ctx;
    if (droppable && Serial.availableForWrite() < n)
        return 0;
    /* A reply is at most PROTO_MAX_FRAME bytes: waiting for room costs at most one
     * transmit buffer's time on the wire (64 bytes = 5.6 ms at 115200 baud). */
    Serial.write(bytes, n);
    return 1;
}

void link_poll(board_t *board)
{
    /* Bounded, so a flood of bytes cannot starve the IMU schedule or the watchdog. */
    for (uint8_t i = 0; i < SERIAL_RX_BUFFER_SIZE && Serial.available() > 0; i++)
        board_rx_byte(board, (uint8_t)Serial.read(), millis());
}
