/* A DW1000 at register level, for the host build and the tests: it answers SPI transactions as
 * the chip does (the 1-3 byte header, register IDs, lengths and sub-addresses, read-only and
 * write-only registers, write-1-to-clear status bits, the accumulator's dummy octet), keeps its
 * own 40-bit clock, carries out delayed TX and RX, and takes what a receiver hears from an air
 * function (hal/host/air.c serves a simulated recording).
 *
 * It is also a referee: any transaction the user manual does not allow (a register byte that
 * does not exist, a write to a read-only one, an accumulator read whose length does not account
 * for the dummy octet, the LDE loaded on the wrong clock, a reception with the reset values of
 * the registers user manual 2.5.5 says must be changed) is recorded as a violation, which the
 * tests and node-host treat as a failure. */
#ifndef HOST_DW1000_MODEL_H
#define HOST_DW1000_MODEL_H

#include <stddef.h>
#include <stdint.h>

#include "radio.h"

/* What the air delivers to a receiver in one slot. */
struct dwm_frame {
    uint8_t lost; /* the frame was sent but not received (a PHR / CRC error, a missed preamble) */
    uint16_t fp_index, fp_ampl1, fp_ampl2, fp_ampl3, cir_pwr, rxpacc, rxpacc_nosat, std_noise, lde_threshold;
    uint16_t window_start_tap; /* accumulator index of taps[0] */
    uint16_t n_taps;
    const uint8_t *taps; /* n_taps x (i16 real, i16 imaginary), little-endian */
    uint8_t payload_len;  /* the frame's bytes without FCS */
    uint8_t payload[32];
};

/* 0 with *out filled, or -1 when nobody transmits what the receiver expects. */
typedef int (*dwm_air_fn)(void *ctx, const struct radio_expect *expect, struct dwm_frame *out);

struct dwm_options {
    uint64_t (*now_ns)(void); /* the model's time */
    uint64_t eui64;           /* OTP words 0 and 1, copied to register 0x01 at power-on */
    uint8_t otp_vbat_3v3;     /* OTP 0x08: the SAR's LVBAT at 3.3 V */
    uint8_t otp_temp_23c;     /* OTP 0x09: the SAR's LTEMP at 23 degC */
    uint16_t supply_mv;       /* what the SAR measures */
    int16_t temperature_cdeg;
    dwm_air_fn air;
    void *air_ctx;
};

void dwm_init(const struct dwm_options *o);
/* RSTn: every register back to its reset value, the LDE microcode gone. */
void dwm_reset(void);
void dwm_select(int low); /* chip select */
void dwm_xfer(const uint8_t *tx, uint8_t *rx, size_t n);
/* The IRQ line (SYS_STATUS & SYS_MASK), after what was due by now has happened. */
int dwm_irq(void);
/* When the pending TX or RX completes (model time in ns), or 0 when none is pending. */
uint64_t dwm_next_event_ns(void);
/* The receiver's expectation for the next reception (board_air_expect). */
void dwm_expect(const struct radio_expect *e);

/* Violations so far, and the text of the first one ("" when none). */
unsigned dwm_violations(void);
const char *dwm_first_violation(void);
void dwm_clear_violations(void);

/* Counters of what the chip did (tests). */
struct dwm_counters {
    uint32_t transactions, tx_frames, rx_frames, rx_lost, rx_timeouts, acc_reads, lde_loads;
};
const struct dwm_counters *dwm_counters(void);
/* A register's bytes as the chip holds them (tests): -1 for an unknown file / sub-address. */
int dwm_peek(uint8_t file, uint16_t sub, uint8_t *out, size_t len);

#endif
