/*
 * frame.h - framing: encode a frame, and a resynchronising parser for the byte stream.
 *
 * The parser keeps at most one frame's worth of bytes.  A byte that cannot start a
 * frame is dropped (n_dropped_bytes); a frame whose LEN is too large or whose CRC is
 * wrong is counted (n_bad_frames) and the parser rescans from the byte after its START,
 * so a frame hidden inside garbage is still found.  Plain C, no AVR headers.
 */
#ifndef GESTURE_FRAME_H
#define GESTURE_FRAME_H

#include <stddef.h>
#include <stdint.h>

#include "../protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct frame_t {
    uint8_t seq;
    uint8_t type;
    uint8_t len;
    uint8_t payload[PROTO_MAX_PAYLOAD];
} frame_t;

typedef struct frame_parser_t {
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t n;                /* bytes held in buf */
    uint16_t n_bad_frames;    /* oversized LEN or CRC mismatch; saturates */
    uint16_t n_dropped_bytes; /* bytes that were not part of any frame; saturates */
} frame_parser_t;

void frame_parser_init(frame_parser_t *p);

/* Append one received byte.  Call frame_parser_next() until it returns 0 after each push. */
void frame_parser_push(frame_parser_t *p, uint8_t byte);

/* Extract the next CRC-valid frame from the held bytes into *out: 1 if one was found. */
int frame_parser_next(frame_parser_t *p, frame_t *out);

/* Write a complete frame into dst (capacity cap); returns its length, 0 if it does not fit. */
size_t frame_encode(uint8_t *dst, size_t cap, uint8_t seq, uint8_t type, const uint8_t *payload,
                    uint8_t len);

#ifdef __cplusplus
}
#endif

#endif
