/*
 * crc16.h - CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor).
 * Check value: crc16("123456789") == 0x29B1.  Plain C, no AVR headers.
 */
#ifndef GESTURE_CRC16_H
#define GESTURE_CRC16_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

uint16_t crc16_update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t *data, size_t n);

#ifdef __cplusplus
}
#endif

#endif
