/* CRC-8 and CRC-32 by 256-entry tables: about 10 cycles a byte on a Cortex-M4 (PROTOCOL.md 2.1). */
#include "crc.h"

#include "pcc_protocol.h"

uint8_t pcc_crc8(const uint8_t *data, size_t n)
{
    uint8_t c = 0;
    for (size_t i = 0; i < n; i++) {
        c = pcc_crc8_table[c ^ data[i]];
    }
    return c;
}

uint32_t pcc_crc32_update(uint32_t crc, const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        crc = pcc_crc32_table[(crc ^ data[i]) & 0xFFu] ^ (crc >> 8);
    }
    return crc;
}

uint32_t pcc_crc32(const uint8_t *data, size_t n)
{
    return pcc_crc32_update(PCC_CRC32_INIT, data, n) ^ PCC_CRC32_XOROUT;
}
