/* The UWB side of the node as the state machine sees it: a slot's blink out, a slot's frame in,
 * and the registers CIR_REPORT carries. dw1000/radio.c implements it with the DW1000 driver, on
 * the board over SPIM and on the host over the register-level model. */
#ifndef NODE_RADIO_H
#define NODE_RADIO_H

#include <stdint.h>

#include "pcc_protocol.h"

/* One received frame's registers, as PROTOCOL.md 5.8 lists them (raw, never converted). */
struct radio_diag {
    uint64_t rx_timestamp; /* RX_STAMP, 40 bits */
    uint16_t fp_index;
    uint16_t fp_ampl1;
    uint16_t fp_ampl2;
    uint16_t fp_ampl3;
    uint16_t cir_pwr;
    uint16_t rxpacc;
    uint16_t rxpacc_nosat;
    uint16_t std_noise;
    uint16_t lde_threshold;
    uint16_t window_start_tap;
    uint8_t flags; /* PCC_CIR_LDE_ERROR, PCC_CIR_RXPACC_SATURATED */
};

/* Which transmitter a slot belongs to, and in which superframe. The node checks a received blink
 * against it; the host build's simulated air uses it to put that slot's frame of the recording on
 * the air (as the Python emulator's world does, PROTOCOL.md 7). The board's radio ignores it. */
struct radio_expect {
    uint8_t tx_node;
    uint8_t rx_node;
    uint32_t superframe_seq;
};

enum radio_event {
    RADIO_BUSY = 0,    /* nothing yet */
    RADIO_TX_DONE,     /* the blink went out */
    RADIO_RX_GOOD,     /* a frame with a good CRC: its registers are ready */
    RADIO_RX_FAILED,   /* PHR or CRC error, SFD or preamble timeout, or no frame in the window */
    RADIO_LATE,        /* the slot time had passed when the transceiver was programmed */
};

/* Reset the chip, check its device id, load the LDE microcode. 0, or -1 for a wrong device id. */
int radio_init(uint32_t *device_id, uint64_t *eui64);
/* Program channel, PRF, data rate, preamble, PAC, SFD and the tuning registers of a CONFIG the
 * node already validated. */
void radio_configure(const struct pcc_config *cfg);
/* SYNC arrived: latch the chip's time as superframe time 0. */
void radio_mark_superframe(void);
/* Delayed transmission of `frame` (the chip appends the 2-byte FCS) at time 0 + offset_us. */
enum radio_event radio_transmit_at(uint32_t offset_us, const uint8_t *frame, uint8_t len);
/* Delayed reception from time 0 + offset_us for at most window_us. */
enum radio_event radio_listen_at(uint32_t offset_us, uint32_t window_us, const struct radio_expect *expect);
/* What the transceiver did since; RADIO_BUSY while it is still at it. */
enum radio_event radio_poll(void);
/* The received frame's bytes (FCS excluded); returns their number (at most `max`). */
uint8_t radio_read_frame(uint8_t *buf, uint8_t max);
/* The diagnostics and the accumulator window (PROTOCOL.md 3.5) of the received frame: `taps`
 * receives cir_taps x 4 bytes exactly as register 0x25 holds them. */
void radio_read_report(struct radio_diag *d, uint16_t cir_taps, uint16_t taps_before_fp, uint8_t *taps);
/* Transceiver off (abort a pending slot). */
void radio_off(void);
/* The chip's SAR readings: temperature in 0.01 degC, supply in mV. */
void radio_sensors(int16_t *temp_cdeg, uint16_t *supply_mv);

/* The board's share: nothing on the DWM1001, the simulated air on the host. */
void board_air_expect(const struct radio_expect *expect);

#endif
