/* The frame check sequences of PROTOCOL.md 2.1, by table (the tables are generated into
 * pcc_protocol.h from the Python codec's definitions). */
#ifndef PCC_CRC_H
#define PCC_CRC_H

#include <stddef.h>
#include <stdint.h>

/* CRC-8/SMBUS: poly 0x07, init 0x00, not reflected, xorout 0x00; crc8("123456789") = 0xF4. */
uint8_t pcc_crc8(const uint8_t *data, size_t n);

/* CRC-32/ISO-HDLC: poly 0x04C11DB7 reflected, init and xorout 0xFFFFFFFF;
 * crc32("123456789") = 0xCBF43926. `pcc_crc32_update` continues a running value that starts at
 * PCC_CRC32_INIT and ends with PCC_CRC32_XOROUT (a frame's CRC spans a header and a payload that
 * may sit in different buffers). */
#define PCC_CRC32_INIT 0xFFFFFFFFu
#define PCC_CRC32_XOROUT 0xFFFFFFFFu
uint32_t pcc_crc32_update(uint32_t crc, const uint8_t *data, size_t n);
uint32_t pcc_crc32(const uint8_t *data, size_t n);

#endif
