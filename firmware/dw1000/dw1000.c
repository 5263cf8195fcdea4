/* DW1000 driver. References are to the DW1000 User Manual v2.12 (sections, and the tables they
 * hold); the register names are those of dw1000_regs.h. */
#include "dw1000.h"

#include <string.h>

#include "board.h"

/* Reads and writes up to this many bytes go out as one SPI transfer together with their header
 * (the nRF52832's SPIM must never be given a 1-byte transfer, errata 58); longer ones stream
 * their data after the header. */
#define DW_SHORT_ACCESS_BYTES 64u

/* -- the one read / write pair -------------------------------------------------------------- */

size_t dw_header(uint8_t *out, uint8_t file, uint16_t sub, int write)
{
    uint8_t op = (uint8_t)((write ? DW_SPI_WRITE : 0u) | (file & DW_SPI_FILE_MASK));
    if (sub == 0) { /* 2.2.1.2, figure 4: one octet, no sub-index */
        out[0] = op;
        return 1;
    }
    out[0] = (uint8_t)(op | DW_SPI_SUB_INDEX);
    if (sub <= DW_SPI_SUB_LOW_MASK) { /* figure 5: a 7-bit sub-index */
        out[1] = (uint8_t)sub;
        return 2;
    }
    out[1] = (uint8_t)(DW_SPI_EXTENDED | (sub & DW_SPI_SUB_LOW_MASK)); /* figure 6: 15 bits */
    out[2] = (uint8_t)((sub >> 7) & 0xFFu);
    return 3;
}

static void transaction(uint8_t file, uint16_t sub, int write, const uint8_t *tx, uint8_t *rx, size_t len)
{
    uint8_t buf[DW_SPI_MAX_HEADER + DW_SHORT_ACCESS_BYTES];
    uint8_t in[DW_SPI_MAX_HEADER + DW_SHORT_ACCESS_BYTES];
    size_t h = dw_header(buf, file, sub, write);
    board_spi_begin();
    if (len <= DW_SHORT_ACCESS_BYTES) {
        if (write) {
            memcpy(buf + h, tx, len);
        } else {
            memset(buf + h, 0, len);
        }
        board_spi_xfer(buf, write ? NULL : in, h + len);
        if (!write) {
            memcpy(rx, in + h, len);
        }
    } else {
        board_spi_xfer(buf, NULL, h);
        board_spi_xfer(tx, rx, len);
    }
    board_spi_end();
}

void dw_read(uint8_t file, uint16_t sub, uint8_t *buf, size_t len)
{
    transaction(file, sub, 0, NULL, buf, len);
}

void dw_write(uint8_t file, uint16_t sub, const uint8_t *buf, size_t len)
{
    transaction(file, sub, 1, buf, NULL, len);
}

static uint64_t le(const uint8_t *b, size_t n)
{
    uint64_t v = 0;
    for (size_t i = n; i-- > 0;) {
        v = (v << 8) | b[i];
    }
    return v;
}

static void put_le(uint8_t *b, uint64_t v, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        b[i] = (uint8_t)(v >> (8 * i));
    }
}

#define DW_READ_N(name, type, n)                       \
    type name(uint8_t file, uint16_t sub)              \
    {                                                  \
        uint8_t b[n];                                  \
        dw_read(file, sub, b, n);                      \
        return (type)le(b, n);                         \
    }
#define DW_WRITE_N(name, type, n)                      \
    void name(uint8_t file, uint16_t sub, type v)      \
    {                                                  \
        uint8_t b[n];                                  \
        put_le(b, v, n);                               \
        dw_write(file, sub, b, n);                     \
    }
DW_READ_N(dw_read8, uint8_t, 1)
DW_READ_N(dw_read16, uint16_t, 2)
DW_READ_N(dw_read32, uint32_t, 4)
DW_READ_N(dw_read40, uint64_t, 5)
DW_WRITE_N(dw_write8, uint8_t, 1)
DW_WRITE_N(dw_write16, uint16_t, 2)
DW_WRITE_N(dw_write32, uint32_t, 4)
DW_WRITE_N(dw_write40, uint64_t, 5)

/* -- configuration tables (chapter 7, the sub-register sections named) ------------------------ */

struct channel_tuning {
    uint8_t channel;
    uint32_t fs_pllcfg;   /* 7.2.44.3 */
    uint8_t fs_plltune;   /* 7.2.44.4 */
    uint32_t rf_txctrl;   /* 7.2.41.4 */
    uint8_t rf_rxctrlh;   /* 7.2.41.3 */
    uint8_t tc_pgdelay;   /* 7.2.43.5 */
    uint32_t power_smart[2];  /* 7.2.31.1, smart TX power (DIS_STXP = 0), 16 / 64 MHz PRF */
    uint32_t power_manual[2]; /* 7.2.31.2, manual TX power (DIS_STXP = 1) */
};

static const struct channel_tuning CHANNELS[] = {
    {1, 0x09000407u, 0x1Eu, 0x00005C40u, 0xD8u, 0xC9u, {0x15355575u, 0x07274767u}, {0x75757575u, 0x67676767u}},
    {2, 0x08400508u, 0x26u, 0x00045CA0u, 0xD8u, 0xC2u, {0x15355575u, 0x07274767u}, {0x75757575u, 0x67676767u}},
    {3, 0x08401009u, 0x56u, 0x00086CC0u, 0xD8u, 0xC5u, {0x0F2F4F6Fu, 0x2B4B6B8Bu}, {0x6F6F6F6Fu, 0x8B8B8B8Bu}},
    {4, 0x08400508u, 0x26u, 0x00045C80u, 0xBCu, 0x95u, {0x1F1F3F5Fu, 0x3A5A7A9Au}, {0x5F5F5F5Fu, 0x9A9A9A9Au}},
    {5, 0x0800041Du, 0xBEu, 0x001E3FE0u, 0xD8u, 0xC0u, {0x0E082848u, 0x25456585u}, {0x48484848u, 0x85858585u}},
    {7, 0x0800041Du, 0xBEu, 0x001E7DE0u, 0xBCu, 0x93u, {0x32527292u, 0x5171B1D1u}, {0x92929292u, 0xD1D1D1D1u}},
};

/* LDE_REPC by preamble code 1 ... 24 (7.2.47.7); divided by 8 at 110 kbps */
static const uint16_t LDE_REPC[24] = {
    0x5998u, 0x5998u, 0x51EAu, 0x428Eu, 0x451Eu, 0x2E14u, 0x8000u, 0x51EAu, 0x28F4u, 0x3332u, 0x3AE0u, 0x3D70u,
    0x3AE0u, 0x35C2u, 0x2B84u, 0x35C2u, 0x3332u, 0x35C2u, 0x35C2u, 0x47AEu, 0x3AE0u, 0x3850u, 0x30A2u, 0x3850u,
};

/* DRX_TUNE2 by PAC size 8, 16, 32, 64 and PRF 16 / 64 MHz (7.2.40.5) */
static const uint32_t DRX_TUNE2[4][2] = {
    {0x311A002Du, 0x313B006Bu}, {0x331A0052u, 0x333B00BEu}, {0x351A009Au, 0x353B015Eu}, {0x371A011Du, 0x373B0296u},
};

#define AGC_TUNE1_16MHZ 0x8870u /* 7.2.36.3 */
#define AGC_TUNE1_64MHZ 0x889Bu
#define AGC_TUNE2_VALUE 0x2502A907u /* 7.2.36.5 */
#define AGC_TUNE3_VALUE 0x0035u     /* 7.2.36.7 */
#define DRX_TUNE1A_16MHZ 0x0087u    /* 7.2.40.3 */
#define DRX_TUNE1A_64MHZ 0x008Du
#define DRX_TUNE1B_110K_LONG 0x0064u /* 7.2.40.4: 110 kbps, preamble > 1024 */
#define DRX_TUNE1B_6M8_64 0x0010u    /* 6.8 Mbps, preamble 64 */
#define DRX_TUNE1B_OTHER 0x0020u
#define DRX_TUNE4H_64 0x0010u /* 7.2.40.10: preamble 64 */
#define DRX_TUNE4H_OTHER 0x0028u
#define LDE_CFG1_VALUE 0x6Du /* 7.2.47.2: NTM = 13, PMULT = 3 */
#define LDE_CFG2_16MHZ 0x1607u /* 7.2.47.6 */
#define LDE_CFG2_64MHZ 0x0607u
#define FS_XTALT_MID 0x70u /* 7.2.44.5: bits 7:5 must be 011, trim 0x10 (mid range) without OTP trim */
#define SAR_STEP_A 0x80u /* 6.4: 0x80 to 0x28:11, then 0x0A and 0x0F to 0x28:12 */
#define SAR_STEP_B1 0x0Au
#define SAR_STEP_B2 0x0Fu
#define SAR_WAIT_US 10u
#define SAR_MV_AT_CAL 3300  /* 6.4: V = (LVBAT - OTP[0x08]) / 173 + 3.3 */
#define SAR_MV_DIV 173
#define SAR_CDEG_AT_CAL 2300 /* T = (LTEMP - OTP[0x09]) x 1.14 + 23 */
#define SAR_CDEG_PER_COUNT 114

static const struct channel_tuning *channel_tuning(uint8_t channel)
{
    for (size_t i = 0; i < sizeof CHANNELS / sizeof CHANNELS[0]; i++) {
        if (CHANNELS[i].channel == channel) {
            return &CHANNELS[i];
        }
    }
    return &CHANNELS[4]; /* channel 5, the chip's default: unreachable for a validated CONFIG */
}

unsigned dw_pac_size(uint16_t preamble_length)
{
    if (preamble_length <= 128) {
        return 8;
    }
    if (preamble_length <= 512) {
        return 16;
    }
    return preamble_length <= 1024 ? 32 : 64;
}

/* TXPSR and PE together (7.2.10, table 16), by preamble length */
static uint32_t preamble_code_bits(uint16_t preamble_length)
{
    switch (preamble_length) {
    case 64: return 0x1u;
    case 128: return 0x5u;
    case 256: return 0x9u;
    case 512: return 0xDu;
    case 1024: return 0x2u;
    case 1536: return 0x6u;
    case 2048: return 0xAu;
    default: return 0x3u; /* 4096 */
    }
}

/* SFD length in symbols (7.2.34, USR_SFD SFD_LENGTH; 4.1.2 for the standard SFD) */
static unsigned sfd_symbols(const struct dw_config *c)
{
    if (c->data_rate_kbps == 110) {
        return 64;
    }
    return c->sfd_mode && c->data_rate_kbps == 850 ? 16 : 8;
}

static uint32_t tx_fctrl; /* TX_FCTRL as configured, TFLEN set per frame */
static uint8_t otp_vbat, otp_temp;

void dw_configure(const struct dw_config *c)
{
    const struct channel_tuning *t = channel_tuning(c->channel);
    unsigned p64 = c->prf_mhz == 64;
    uint32_t prf = p64 ? DW_PRF_64M : DW_PRF_16M;
    uint32_t rate = c->data_rate_kbps == 110 ? DW_BR_110K : c->data_rate_kbps == 850 ? DW_BR_850K : DW_BR_6M8;
    unsigned pac = dw_pac_size(c->preamble_length);
    unsigned pac_index = pac == 8 ? 0 : pac == 16 ? 1 : pac == 32 ? 2 : 3;
    int smart = c->data_rate_kbps == 6800; /* smart TX power only at 6.8 Mbps (7.2.31.1) */

    uint32_t sys_cfg = DW_SYS_CFG_DEFAULT | DW_SYS_CFG_RXWTOE;
    if (c->data_rate_kbps == 110) {
        sys_cfg |= DW_SYS_CFG_RXM110K;
    }
    if (!smart) {
        sys_cfg |= 1u << 18; /* DIS_STXP */
    }
    dw_write32(DW_SYS_CFG, 0, sys_cfg);

    dw_write32(DW_FS_CTRL, DW_FS_PLLCFG, t->fs_pllcfg);
    dw_write8(DW_FS_CTRL, DW_FS_PLLTUNE, t->fs_plltune);
    dw_write8(DW_FS_CTRL, DW_FS_XTALT, FS_XTALT_MID);
    dw_write8(DW_RF_CONF, DW_RF_RXCTRLH, t->rf_rxctrlh);
    uint8_t txctrl[3];
    put_le(txctrl, t->rf_txctrl, sizeof txctrl);
    dw_write(DW_RF_CONF, DW_RF_TXCTRL, txctrl, sizeof txctrl);
    dw_write8(DW_TX_CAL, DW_TC_PGDELAY, t->tc_pgdelay);
    dw_write32(DW_TX_POWER, 0, smart ? t->power_smart[p64] : t->power_manual[p64]);

    dw_write16(DW_AGC_CTRL, DW_AGC_TUNE1, p64 ? AGC_TUNE1_64MHZ : AGC_TUNE1_16MHZ);
    dw_write32(DW_AGC_CTRL, DW_AGC_TUNE2, AGC_TUNE2_VALUE);
    dw_write16(DW_AGC_CTRL, DW_AGC_TUNE3, AGC_TUNE3_VALUE);

    static const uint16_t tune0b[3][2] = {{0x000Au, 0x0016u}, {0x0001u, 0x0006u}, {0x0001u, 0x0002u}}; /* 7.2.40.2 */
    dw_write16(DW_DRX_CONF, DW_DRX_TUNE0B, tune0b[rate][c->sfd_mode ? 1 : 0]);
    dw_write16(DW_DRX_CONF, DW_DRX_TUNE1A, p64 ? DRX_TUNE1A_64MHZ : DRX_TUNE1A_16MHZ);
    uint16_t tune1b = DRX_TUNE1B_OTHER;
    if (c->data_rate_kbps == 110 && c->preamble_length > 1024) {
        tune1b = DRX_TUNE1B_110K_LONG;
    } else if (c->data_rate_kbps == 6800 && c->preamble_length == 64) {
        tune1b = DRX_TUNE1B_6M8_64;
    }
    dw_write16(DW_DRX_CONF, DW_DRX_TUNE1B, tune1b);
    dw_write32(DW_DRX_CONF, DW_DRX_TUNE2, DRX_TUNE2[pac_index][p64]);
    dw_write16(DW_DRX_CONF, DW_DRX_TUNE4H, c->preamble_length == 64 ? DRX_TUNE4H_64 : DRX_TUNE4H_OTHER);
    /* SFD timeout: preamble length + 1 + SFD length - PAC size (7.2.40.7) */
    dw_write16(DW_DRX_CONF, DW_DRX_SFDTOC, (uint16_t)(c->preamble_length + 1u + sfd_symbols(c) - pac));

    dw_write8(DW_LDE_IF, DW_LDE_CFG1, LDE_CFG1_VALUE);
    dw_write16(DW_LDE_IF, DW_LDE_CFG2, p64 ? LDE_CFG2_64MHZ : LDE_CFG2_16MHZ);
    uint16_t repc = LDE_REPC[c->preamble_code - 1u];
    dw_write16(DW_LDE_IF, DW_LDE_REPC, c->data_rate_kbps == 110 ? (uint16_t)(repc >> 3) : repc);

    if (c->sfd_mode) { /* the Decawave SFD: its length goes to USR_SFD (7.2.34) */
        dw_write8(DW_USR_SFD, 0, (uint8_t)sfd_symbols(c));
    }
    uint32_t chan = (uint32_t)c->channel | ((uint32_t)c->channel << DW_CHAN_CTRL_RX_CHAN_SHIFT) |
                    (prf << DW_CHAN_CTRL_RXPRF_SHIFT) | ((uint32_t)c->preamble_code << DW_CHAN_CTRL_TX_PCODE_SHIFT) |
                    ((uint32_t)c->preamble_code << DW_CHAN_CTRL_RX_PCODE_SHIFT);
    if (c->sfd_mode) {
        chan |= DW_CHAN_CTRL_DWSFD | DW_CHAN_CTRL_TNSSFD | DW_CHAN_CTRL_RNSSFD;
    }
    dw_write32(DW_CHAN_CTRL, 0, chan);
    tx_fctrl = (rate << DW_TX_FCTRL_TXBR_SHIFT) | DW_TX_FCTRL_TR | (prf << DW_TX_FCTRL_TXPRF_SHIFT) |
               (preamble_code_bits(c->preamble_length) << DW_TX_FCTRL_TXPSR_SHIFT);
    dw_write32(DW_TX_FCTRL, 0, tx_fctrl); /* TFLEN follows with each frame */
}

/* -- life cycle ---------------------------------------------------------------------------- */

uint32_t dw_otp_read(uint16_t address)
{
    dw_write16(DW_OTP_IF, DW_OTP_ADDR, address);
    dw_write16(DW_OTP_IF, DW_OTP_CTRL, DW_OTP_CTRL_OTPRDEN | DW_OTP_CTRL_OTPREAD);
    dw_write16(DW_OTP_IF, DW_OTP_CTRL, 0); /* OTPREAD clears itself, OTPRDEN does not */
    return dw_read32(DW_OTP_IF, DW_OTP_RDAT);
}

/* The events the IRQ line reports (SYS_MASK, 7.2.16): a sent frame, a good frame, every error. */
#define DW_IRQ_EVENTS (DW_STATUS_TXFRS | DW_STATUS_RXFCG | DW_STATUS_RX_ERRORS | DW_STATUS_HPDWARN)

int dw_init(uint32_t *device_id, uint64_t *eui64)
{
    board_dw_reset();
    *device_id = dw_read32(DW_DEV_ID, 0);
    uint8_t eui[DW_EUI_LEN];
    dw_read(DW_EUI, 0, eui, sizeof eui);
    *eui64 = le(eui, sizeof eui);
    if (*device_id != DW_DEV_ID_VALUE) {
        return -1;
    }
    /* 2.5.5.10: the LDE microcode is loaded from ROM with the system clock on the crystal; the OTP
     * reads of the SAR calibration run on the same clock (6.3.3) */
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, DW_PMSC_CTRL0_LDE_LOAD);
    otp_vbat = (uint8_t)dw_otp_read(DW_OTP_VBAT_3V3);
    otp_temp = (uint8_t)dw_otp_read(DW_OTP_TEMP_23C);
    dw_write16(DW_OTP_IF, DW_OTP_CTRL, DW_OTP_CTRL_LDELOAD);
    board_delay_us(DW_LDE_LOAD_WAIT_US);
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, DW_PMSC_CTRL0_LDE_DONE);
    dw_write32(DW_SYS_MASK, 0, DW_IRQ_EVENTS);
    dw_write32(DW_SYS_CFG, 0, DW_SYS_CFG_DEFAULT | DW_SYS_CFG_RXWTOE);
    dw_clear_status(0xFFFFFFFFu);
    return 0;
}

/* -- time and the transceiver -------------------------------------------------------------- */

uint64_t dw_sys_time(void)
{
    return dw_read40(DW_SYS_TIME, 0);
}

uint64_t dw_time_add_us(uint64_t at, uint32_t us)
{
    return (at + (uint64_t)us * DW_TIME_UNITS_PER_US_X10 / 10u) & DW_TIME_MASK;
}

uint32_t dw_status(void)
{
    return dw_read32(DW_SYS_STATUS, 0);
}

void dw_clear_status(uint32_t bits)
{
    dw_write32(DW_SYS_STATUS, 0, bits);
}

void dw_trx_off(void)
{
    dw_write8(DW_SYS_CTRL, 0, (uint8_t)DW_SYS_CTRL_TRXOFF);
    dw_clear_status(DW_STATUS_TX_ALL | DW_STATUS_RX_ALL | DW_STATUS_HPDWARN);
}

/* After a delayed start: HPDWARN says the time had passed (7.2.17); cancel then. */
static int started_in_time(void)
{
    if (dw_status() & DW_STATUS_HPDWARN) {
        dw_trx_off();
        return -1;
    }
    return 0;
}

int dw_tx_at(uint64_t at, const uint8_t *frame, uint8_t len)
{
    dw_write(DW_TX_BUFFER, 0, frame, len);
    uint32_t fctrl = tx_fctrl | ((uint32_t)(len + 2u) & DW_TX_FCTRL_TFLEN_MASK); /* + the FCS */
    dw_write32(DW_TX_FCTRL, 0, fctrl);
    dw_write40(DW_DX_TIME, 0, at);
    dw_write8(DW_SYS_CTRL, 0, (uint8_t)(DW_SYS_CTRL_TXSTRT | DW_SYS_CTRL_TXDLYS));
    return started_in_time();
}

static void frame_wait_timeout(uint32_t timeout_us)
{
    uint32_t units = (uint32_t)(((uint64_t)timeout_us * 10000u + DW_FWTO_UNIT_NS_X10 - 1u) / DW_FWTO_UNIT_NS_X10);
    dw_write16(DW_RX_FWTO, 0, (uint16_t)(units > 0xFFFFu ? 0xFFFFu : units));
}

int dw_rx_at(uint64_t at, uint32_t timeout_us)
{
    frame_wait_timeout(timeout_us);
    dw_write40(DW_DX_TIME, 0, at);
    dw_write16(DW_SYS_CTRL, 0, (uint16_t)(DW_SYS_CTRL_RXENAB | DW_SYS_CTRL_RXDLYE));
    return started_in_time();
}

void dw_rx_now(uint32_t timeout_us)
{
    frame_wait_timeout(timeout_us);
    dw_write16(DW_SYS_CTRL, 0, (uint16_t)DW_SYS_CTRL_RXENAB);
}

uint32_t dw_time_diff_us(uint64_t from, uint64_t to)
{
    return (uint32_t)(((to - from) & DW_TIME_MASK) * 10u / DW_TIME_UNITS_PER_US_X10);
}

void dw_read_accumulator(uint16_t first_tap, uint16_t n_taps, uint8_t *out)
{
    /* 7.2.38: the accumulator is read with its clocks forced on (PMSC_CTRL0 FACE, AMCE and RXCLKS
     * on the PLL, 7.2.50.1), and they are released after */
    uint16_t pmsc = dw_read16(DW_PMSC, DW_PMSC_CTRL0);
    uint16_t on = (uint16_t)((pmsc & ~DW_PMSC_CTRL0_RXCLKS_MASK) | DW_PMSC_CTRL0_RXCLKS_PLL | DW_PMSC_CTRL0_FACE |
                             DW_PMSC_CTRL0_AMCE);
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, on);
    uint8_t head[DW_SPI_MAX_HEADER + DW_ACC_DUMMY_BYTES];
    uint8_t dummy[DW_SPI_MAX_HEADER + DW_ACC_DUMMY_BYTES];
    size_t h = dw_header(head, DW_ACC_MEM, (uint16_t)(first_tap * DW_ACC_TAP_BYTES), 0);
    head[h] = 0;
    board_spi_begin();
    board_spi_xfer(head, dummy, h + DW_ACC_DUMMY_BYTES); /* the header out, then the dummy octet in */
    board_spi_xfer(NULL, out, (size_t)n_taps * DW_ACC_TAP_BYTES);
    board_spi_end();
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, (uint16_t)(pmsc & ~(DW_PMSC_CTRL0_RXCLKS_MASK | DW_PMSC_CTRL0_FACE |
                                                            DW_PMSC_CTRL0_AMCE)));
}

void dw_sensors(int16_t *temp_cdeg, uint16_t *supply_mv)
{
    dw_write8(DW_RF_CONF, DW_RF_SAR_A, SAR_STEP_A);
    dw_write8(DW_RF_CONF, DW_RF_SAR_B, SAR_STEP_B1);
    dw_write8(DW_RF_CONF, DW_RF_SAR_B, SAR_STEP_B2);
    dw_write8(DW_TX_CAL, DW_TC_SARC, 0);
    dw_write8(DW_TX_CAL, DW_TC_SARC, DW_TC_SARC_CTRL);
    board_delay_us(SAR_WAIT_US);
    uint16_t sar = dw_read16(DW_TX_CAL, DW_TC_SARL);
    dw_write8(DW_TX_CAL, DW_TC_SARC, 0);
    int lvbat = sar & 0xFF, ltemp = sar >> 8;
    *supply_mv = (uint16_t)(SAR_MV_AT_CAL + (lvbat - otp_vbat) * 1000 / SAR_MV_DIV);
    *temp_cdeg = (int16_t)(SAR_CDEG_AT_CAL + (ltemp - otp_temp) * SAR_CDEG_PER_COUNT);
}
