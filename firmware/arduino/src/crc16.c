/* crc16.c - bitwise CRC-16/CCITT-FALSE; no table, so it costs no SRAM or flash on the AVR. */
#include "crc16.h"

#include "../protocol.h"

uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    crc ^= (uint16_t)((uint16_t)byte << 8);
    for (uint8_t bit = 0; bit < 8; bit++) {
        if (crc & 0x8000u)
            crc = (uint16_t)((crc << 1) ^ PROTO_CRC_POLY);
        else
            crc = (uint16_t)(crc << 1);
    }
    return crc;
}

uint16_t crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = PROTO_CRC_INIT;
    for (size_t i = 0; i < n; i++)
        crc = crc16_update(crc, data[i]);
    return crc;
}
