/* DW1000 driver: what the node needs of the chip and nothing more.
 *
 * As in Zephyr's ieee802154_dw1000.c, every access goes through one read / write pair that builds
 * the 1-3 byte SPI header (user manual 2.2.1.2); register names come from dw1000_regs.h only.
 * Timed operations use the chip's own clock (delayed TX and RX by DX_TIME, the frame wait timeout
 * by RX_FWTO), never a busy wait. */
#ifndef DW1000_DW1000_H
#define DW1000_DW1000_H

#include <stddef.h>
#include <stdint.h>

#include "dw1000_regs.h"

/* The radio settings of a CONFIG (PROTOCOL.md 5.3), already validated. */
struct dw_config {
    uint8_t channel;
    uint8_t prf_mhz;
    uint16_t preamble_length;
    uint16_t data_rate_kbps;
    uint8_t preamble_code;
    uint8_t sfd_mode; /* 0 IEEE 802.15.4 SFD, 1 Decawave SFD */
};

/* The SPI header for `file` at `sub`: returns its length, 1 (no sub-index), 2 (sub < 128) or 3. */
size_t dw_header(uint8_t *out, uint8_t file, uint16_t sub, int write);
void dw_read(uint8_t file, uint16_t sub, uint8_t *buf, size_t len);
void dw_write(uint8_t file, uint16_t sub, const uint8_t *buf, size_t len);
uint8_t dw_read8(uint8_t file, uint16_t sub);
uint16_t dw_read16(uint8_t file, uint16_t sub);
uint32_t dw_read32(uint8_t file, uint16_t sub);
uint64_t dw_read40(uint8_t file, uint16_t sub);
void dw_write8(uint8_t file, uint16_t sub, uint8_t v);
void dw_write16(uint8_t file, uint16_t sub, uint16_t v);
void dw_write32(uint8_t file, uint16_t sub, uint32_t v);
void dw_write40(uint8_t file, uint16_t sub, uint64_t v);

/* Reset, device id check, LDE microcode load, interrupt mask. 0, or -1 if the id is not the
 * DW1000's (the id read is returned all the same). */
int dw_init(uint32_t *device_id, uint64_t *eui64);
/* Channel, PRF, data rate, preamble length and code, PAC and SFD with their tuning registers
 * (user manual 2.5.5 and the tables of chapter 7). */
void dw_configure(const struct dw_config *c);
/* The preamble acquisition chunk for a preamble length (user manual 4.1.1, table 6). */
unsigned dw_pac_size(uint16_t preamble_length);
/* SYS_TIME, 40 bits. */
uint64_t dw_sys_time(void);
/* chip time `at` + `us` microseconds, on the 40-bit clock */
uint64_t dw_time_add_us(uint64_t at, uint32_t us);
/* Delayed transmission of `len` bytes (+ the FCS the chip adds) at chip time `at`; -1 when `at`
 * was already past (HPDWARN), the transmission is then cancelled. */
int dw_tx_at(uint64_t at, const uint8_t *frame, uint8_t len);
/* Delayed reception from chip time `at`, giving up `timeout_us` after it; -1 when late. */
int dw_rx_at(uint64_t at, uint32_t timeout_us);
/* Reception from now on, giving up after `timeout_us`. */
void dw_rx_now(uint32_t timeout_us);
/* Microseconds from chip time `from` to `to` (to later than from by less than 8.6 s). */
uint32_t dw_time_diff_us(uint64_t from, uint64_t to);
/* Transceiver off, every TX and RX event cleared. */
void dw_trx_off(void);
uint32_t dw_status(void);
void dw_clear_status(uint32_t bits);
/* `n_taps` accumulator taps from `first_tap` into `out` (4 bytes each, register order); the dummy
 * octet the chip sends first (user manual 7.2.38) is read and dropped. */
void dw_read_accumulator(uint16_t first_tap, uint16_t n_taps, uint8_t *out);
/* A 32-bit word of OTP memory (user manual 6.3.3). */
uint32_t dw_otp_read(uint16_t address);
/* Temperature (0.01 degC) and supply (mV) from the SAR (user manual 6.4). */
void dw_sensors(int16_t *temp_cdeg, uint16_t *supply_mv);

#endif
