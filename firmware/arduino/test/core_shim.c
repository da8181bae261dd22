/*
 * core_shim.c - a flat C API over the core for ctypes (tests/firmware/test_core_differential.py).
 * Built into $(BUILD)/host/libboardcore.so by `make hostlib`; not part of the firmware.
 */
#include <stdlib.h>
#include <string.h>

#include "../src/safety.h"

typedef struct {
    board_t board;
    uint8_t out[16384];
    size_t n_out;
    int refuse_droppable;
} shim_t;

static int shim_emit(void *ctx, const uint8_t *bytes, uint8_t n, uint8_t droppable)
{
    shim_t *s = (shim_t *)ctx;
    if ((droppable && s->refuse_droppable) || s->n_out + n > sizeof(s->out))
        return 0;
    memcpy(s->out + s->n_out, bytes, n);
    s->n_out += n;
    return 1;
}

shim_t *shim_new(void)
{
    return (shim_t *)calloc(1, sizeof(shim_t));
}

void shim_free(shim_t *s)
{
    free(s);
}

void shim_init(shim_t *s, uint8_t reset_cause, uint32_t now_ms)
{
    board_init(&s->board, reset_cause, now_ms, shim_emit, s);
}

void shim_rx(shim_t *s, const uint8_t *data, size_t n, uint32_t now_ms)
{
    for (size_t i = 0; i < n; i++)
        board_rx_byte(&s->board, data[i], now_ms);
}

void shim_tick(shim_t *s, uint32_t now_ms)
{
    board_tick(&s->board, now_ms);
}

void shim_imu(shim_t *s, uint32_t now_ms, uint32_t now_us, int ok, const int16_t *raw)
{
    board_imu_result(&s->board, now_ms, now_us, ok, raw);
}

void shim_refuse_droppable(shim_t *s, int refuse)
{
    s->refuse_droppable = refuse;
}

size_t shim_take(shim_t *s, uint8_t *dst, size_t cap)
{
    size_t n = s->n_out < cap ? s->n_out : cap;
    memcpy(dst, s->out, n);
    memmove(s->out, s->out + n, s->n_out - n);
    s->n_out -= n;
    return n;
}

/* claw right, claw left, armed, session, hb_fresh, alarms, imu_health, last_seq */
void shim_state(const shim_t *s, uint8_t *out)
{
    const board_t *b = &s->board;
    out[0] = b->claw[CLAW_RIGHT];
    out[1] = b->claw[CLAW_LEFT];
    out[2] = b->armed;
    out[3] = b->session;
    out[4] = b->hb_fresh;
    out[5] = b->alarms;
    out[6] = b->imu_health;
    out[7] = b->last_seq;
}
