/* link.h - the host link on the USB serial port (UART0). */
#ifndef GESTURE_LINK_H
#define GESTURE_LINK_H

#include <stdint.h>

#include "src/safety.h"

void link_init(void);

/* board_emit_fn: write one frame; a droppable frame is refused (0) if it does not fit
 * in the transmit buffer now, any other frame waits for room. */
int link_emit(void *ctx, const uint8_t *bytes, uint8_t n, uint8_t droppable);

/* Feed the bytes received so far (at most one receive buffer's worth) to the board. */
void link_poll(board_t *board);

#endif
