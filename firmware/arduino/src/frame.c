/* frame.c - see frame.h. */
#include "frame.h"

#include <string.h>

#include "crc16.h"

static void sat_inc(uint16_t *counter)
{
    if (*counter != 0xFFFFu)
        (*counter)++;
}

/* Drop the first k held bytes. */
static void discard(frame_parser_t *p, uint8_t k)
{
    memmove(p->buf, p->buf + k, (size_t)(p->n - k));
    p->n = (uint8_t)(p->n - k);
}

void frame_parser_init(frame_parser_t *p)
{
    memset(p, 0, sizeof(*p));
}

void frame_parser_push(frame_parser_t *p, uint8_t byte)
{
    /* frame_parser_next() leaves fewer than PROTO_MAX_FRAME bytes, so this always fits;
     * the check only guards against a caller that forgot to call it. */
    if (p->n >= PROTO_MAX_FRAME) {
        discard(p, 1);
        sat_inc(&p->n_dropped_bytes);
    }
    p->buf[p->n++] = byte;
}

int frame_parser_next(frame_parser_t *p, frame_t *out)
{
    while (p->n > 0) {
        if (p->buf[0] != PROTO_START_BYTE) {
            discard(p, 1);
            sat_inc(&p->n_dropped_bytes);
            continue;
        }
        if (p->n < 2)
            return 0;
        uint8_t len = p->buf[1];
        if (len > PROTO_MAX_PAYLOAD) {
            sat_inc(&p->n_bad_frames);
            discard(p, 1);
            continue;
        }
        uint8_t total = (uint8_t)(PROTO_HEADER_LEN + len + PROTO_CRC_LEN);
        if (p->n < total)
            return 0;
        uint16_t want = crc16(p->buf + 1, (size_t)(PROTO_HEADER_LEN - 1 + len));
        uint16_t got = (uint16_t)(((uint16_t)p->buf[total - 2] << 8) | p->buf[total - 1]);
        if (want != got) {
            sat_inc(&p->n_bad_frames);
            discard(p, 1);
            continue;
        }
        out->len = len;
        out->seq = p->buf[2];
        out->type = p->buf[3];
        memcpy(out->payload, p->buf + PROTO_HEADER_LEN, len);
        discard(p, total);
        return 1;
    }
    return 0;
}

size_t frame_encode(uint8_t *dst, size_t cap, uint8_t seq, uint8_t type, const uint8_t *payload,
                    uint8_t len)
{
    size_t total = (size_t)PROTO_HEADER_LEN + len + PROTO_CRC_LEN;
    if (len > PROTO_MAX_PAYLOAD || total > cap)
        return 0;
    dst[0] = PROTO_START_BYTE;
    dst[1] = len;
    dst[2] = seq;
    dst[3] = type;
    if (len)
        memcpy(dst + PROTO_HEADER_LEN, payload, len);
    uint16_t crc = crc16(dst + 1, (size_t)(PROTO_HEADER_LEN - 1 + len));
    dst[total - 2] = (uint8_t)(crc >> 8);
    dst[total - 1] = (uint8_t)(crc & 0xFF);
    return total;
}
