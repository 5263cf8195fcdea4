/* node/radio.h on the DW1000: slots as delayed TX / RX from the SYNC's chip time, and the
 * registers of a received frame read for CIR_REPORT (PROTOCOL.md 3.5, 5.8). */
#include "radio.h"

#include "board.h"
#include "dw1000.h"

/* Receptions wait this long for LDEDONE / LDEERR after RXFCG before giving up on the LDE. */
#define RADIO_LDE_POLLS 8u
/* A late reception is still started when at least this much of its window is left: a blink
 * (about 170 us at 6.8 Mbps) and some of the guard. */
#define RADIO_MIN_LISTEN_US 400u

static uint64_t t0_chip;       /* SYS_TIME when the SYNC arrived */
static uint32_t last_status;   /* SYS_STATUS of the last reception */
static uint16_t acc_taps = DW_ACC_TAPS_64MHZ;

int radio_init(uint32_t *device_id, uint64_t *eui64)
{
    int r = dw_init(device_id, eui64);
    if (*eui64 == 0xFFFFFFFFFFFFFFFFull) { /* unprogrammed OTP reads as all ones: INFO says 0 */
        *eui64 = 0;
    }
    return r;
}

void radio_configure(const struct pcc_config *cfg)
{
    struct dw_config c = {
        .channel = cfg->channel, .prf_mhz = cfg->prf_mhz, .preamble_length = cfg->preamble_length,
        .data_rate_kbps = cfg->data_rate_kbps, .preamble_code = cfg->preamble_code, .sfd_mode = cfg->sfd_mode,
    };
    dw_trx_off();
    dw_configure(&c);
    acc_taps = cfg->prf_mhz == 16 ? DW_ACC_TAPS_16MHZ : DW_ACC_TAPS_64MHZ;
}

void radio_mark_superframe(void)
{
    t0_chip = dw_sys_time();
}

enum radio_event radio_transmit_at(uint32_t offset_us, const uint8_t *frame, uint8_t len)
{
    return dw_tx_at(dw_time_add_us(t0_chip, offset_us), frame, len) ? RADIO_LATE : RADIO_BUSY;
}

enum radio_event radio_listen_at(uint32_t offset_us, uint32_t window_us, const struct radio_expect *expect)
{
    board_air_expect(expect);
    uint64_t at = dw_time_add_us(t0_chip, offset_us);
    if (dw_rx_at(at, window_us) == 0) {
        return RADIO_BUSY;
    }
    /* programmed late: the window opened before the slot by a guard, so the frame may still come;
     * listen for what is left of it */
    uint32_t late_us = dw_time_diff_us(at, dw_sys_time());
    if (late_us + RADIO_MIN_LISTEN_US >= window_us) {
        return RADIO_LATE;
    }
    board_air_expect(expect);
    dw_rx_now(window_us - late_us);
    return RADIO_BUSY;
}

enum radio_event radio_poll(void)
{
    if (!board_dw_irq()) {
        return RADIO_BUSY;
    }
    uint32_t st = dw_status();
    if (st & DW_STATUS_TXFRS) {
        dw_clear_status(DW_STATUS_TX_ALL);
        return RADIO_TX_DONE;
    }
    if (st & DW_STATUS_RXFCG) {
        /* the timestamp and first-path registers are valid once the LDE is done (4.1.6, 7.2.23) */
        for (unsigned i = 0; i < RADIO_LDE_POLLS && !(st & (DW_STATUS_LDEDONE | DW_STATUS_LDEERR)); i++) {
            st = dw_status();
        }
        last_status = st;
        dw_clear_status(DW_STATUS_RX_ALL);
        return RADIO_RX_GOOD;
    }
    if (st & (DW_STATUS_RX_ERRORS | DW_STATUS_HPDWARN)) {
        dw_trx_off(); /* the receiver stays off: the next slot programs it again */
        return RADIO_RX_FAILED;
    }
    return RADIO_BUSY; /* an event the mask does not report: spurious */
}

uint8_t radio_read_frame(uint8_t *buf, uint8_t max)
{
    uint32_t finfo = dw_read32(DW_RX_FINFO, 0);
    uint8_t len = (uint8_t)(finfo & DW_RX_FINFO_RXFLEN_MASK);
    len = len >= 2 ? (uint8_t)(len - 2u) : 0u; /* RXFLEN counts the 2-byte FCS */
    if (len > max) {
        len = max;
    }
    dw_read(DW_RX_BUFFER, 0, buf, len);
    return len;
}

void radio_read_report(struct radio_diag *d, uint16_t cir_taps, uint16_t taps_before_fp, uint8_t *taps)
{
    uint8_t t[DW_RX_TIME_RX_RAWST]; /* RX_STAMP, FP_INDEX, FP_AMPL1 */
    uint8_t q[DW_RX_FQUAL_LEN];
    dw_read(DW_RX_TIME, 0, t, sizeof t);
    dw_read(DW_RX_FQUAL, 0, q, sizeof q);
    uint32_t finfo = dw_read32(DW_RX_FINFO, 0);
    d->rx_timestamp = pcc_get_u40(t + DW_RX_TIME_RX_STAMP);
    d->fp_index = pcc_get_u16(t + DW_RX_TIME_FP_INDEX);
    d->fp_ampl1 = pcc_get_u16(t + DW_RX_TIME_FP_AMPL1);
    d->std_noise = pcc_get_u16(q + DW_RX_FQUAL_STD_NOISE);
    d->fp_ampl2 = pcc_get_u16(q + DW_RX_FQUAL_FP_AMPL2);
    d->fp_ampl3 = pcc_get_u16(q + DW_RX_FQUAL_FP_AMPL3);
    d->cir_pwr = pcc_get_u16(q + DW_RX_FQUAL_CIR_PWR);
    d->rxpacc = (uint16_t)((finfo >> DW_RX_FINFO_RXPACC_SHIFT) & DW_RX_FINFO_RXPACC_MASK);
    d->rxpacc_nosat = dw_read16(DW_DRX_CONF, DW_RXPACC_NOSAT);
    d->lde_threshold = dw_read16(DW_LDE_IF, DW_LDE_THRESH);
    d->flags = 0;
    if (last_status & DW_STATUS_LDEERR) {
        d->flags |= PCC_CIR_LDE_ERROR;
    }
    if (d->rxpacc != d->rxpacc_nosat) {
        d->flags |= PCC_CIR_RXPACC_SATURATED;
    }
    /* PROTOCOL.md 3.5: floor(FP_INDEX / 64) - taps_before_fp, clipped to 0 ... acc_len - cir_taps */
    int32_t start = (int32_t)(d->fp_index >> 6) - (int32_t)taps_before_fp;
    int32_t last = (int32_t)acc_taps - (int32_t)cir_taps;
    if (start > last) {
        start = last;
    }
    if (start < 0) {
        start = 0;
    }
    d->window_start_tap = (uint16_t)start;
    dw_read_accumulator((uint16_t)start, cir_taps, taps);
}

void radio_off(void)
{
    dw_trx_off();
}

void radio_sensors(int16_t *temp_cdeg, uint16_t *supply_mv)
{
    dw_sensors(temp_cdeg, supply_mv);
}
