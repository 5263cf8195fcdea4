/* The DW1000 register-level model. Register facts are those of dw1000_regs.h (user manual v2.12,
 * chapter 7); the rules it referees are cited where they are checked. */
#include "dw1000_model.h"

#include <stdio.h>
#include <string.h>

#include "dw1000_regs.h"

enum access { RO, RW, WO, SRW };

struct reg {
    uint8_t file;
    uint16_t sub;
    uint16_t len;
    uint8_t access;
    uint32_t at; /* offset of its bytes in `mem` */
};

/* Every register byte the model knows, by file and sub-address (7.1, table 22 and the sub-register
 * maps of 7.2.36 - 7.2.50). Bytes of a file that no entry covers are reserved. */
static struct reg REGS[] = {
    {DW_DEV_ID, 0, DW_DEV_ID_LEN, RO, 0},
    {DW_EUI, 0, DW_EUI_LEN, RW, 0},
    {DW_PANADR, 0, DW_PANADR_LEN, RW, 0},
    {DW_SYS_CFG, 0, DW_SYS_CFG_LEN, RW, 0},
    {DW_SYS_TIME, 0, DW_SYS_TIME_LEN, RO, 0},
    {DW_TX_FCTRL, 0, DW_TX_FCTRL_LEN, RW, 0},
    {DW_TX_BUFFER, 0, DW_TX_BUFFER_LEN, WO, 0},
    {DW_DX_TIME, 0, DW_DX_TIME_LEN, RW, 0},
    {DW_RX_FWTO, 0, DW_RX_FWTO_LEN, RW, 0},
    {DW_SYS_CTRL, 0, DW_SYS_CTRL_LEN, SRW, 0},
    {DW_SYS_MASK, 0, DW_SYS_MASK_LEN, RW, 0},
    {DW_SYS_STATUS, 0, DW_SYS_STATUS_LEN, SRW, 0},
    {DW_RX_FINFO, 0, DW_RX_FINFO_LEN, RO, 0},
    {DW_RX_BUFFER, 0, DW_RX_BUFFER_LEN, RO, 0},
    {DW_RX_FQUAL, 0, DW_RX_FQUAL_LEN, RO, 0},
    {DW_RX_TTCKI, 0, DW_RX_TTCKI_LEN, RO, 0},
    {DW_RX_TTCKO, 0, DW_RX_TTCKO_LEN, RO, 0},
    {DW_RX_TIME, 0, DW_RX_TIME_LEN, RO, 0},
    {DW_TX_TIME, 0, DW_TX_TIME_LEN, RO, 0},
    {DW_TX_ANTD, 0, DW_TX_ANTD_LEN, RW, 0},
    {DW_SYS_STATE, 0, DW_SYS_STATE_LEN, RO, 0},
    {DW_TX_POWER, 0, DW_TX_POWER_LEN, RW, 0},
    {DW_CHAN_CTRL, 0, DW_CHAN_CTRL_LEN, RW, 0},
    {DW_USR_SFD, 0, DW_USR_SFD_LEN, RW, 0},
    {DW_AGC_CTRL, 0x02, 2, RW, 0}, /* AGC_CTRL1 */
    {DW_AGC_CTRL, DW_AGC_TUNE1, 2, RW, 0},
    {DW_AGC_CTRL, DW_AGC_TUNE2, 4, RW, 0},
    {DW_AGC_CTRL, DW_AGC_TUNE3, 2, RW, 0},
    {DW_AGC_CTRL, DW_AGC_STAT1, 3, RO, 0},
    {DW_EXT_SYNC, 0, DW_EXT_SYNC_LEN, RW, 0},
    {DW_ACC_MEM, 0, DW_ACC_MEM_LEN, RO, 0},
    {DW_DRX_CONF, DW_DRX_TUNE0B, 2, RW, 0},
    {DW_DRX_CONF, DW_DRX_TUNE1A, 2, RW, 0},
    {DW_DRX_CONF, DW_DRX_TUNE1B, 2, RW, 0},
    {DW_DRX_CONF, DW_DRX_TUNE2, 4, RW, 0},
    {DW_DRX_CONF, DW_DRX_SFDTOC, 2, RW, 0},
    {DW_DRX_CONF, DW_DRX_PRETOC, 2, RW, 0},
    {DW_DRX_CONF, DW_DRX_TUNE4H, 2, RW, 0},
    {DW_DRX_CONF, DW_DRX_CAR_INT, 3, RO, 0},
    {DW_DRX_CONF, DW_RXPACC_NOSAT, 2, RO, 0},
    {DW_RF_CONF, 0x00, 4, RW, 0},
    {DW_RF_CONF, DW_RF_RXCTRLH, 1, RW, 0},
    {DW_RF_CONF, DW_RF_TXCTRL, 3, RW, 0},
    {DW_RF_CONF, DW_RF_SAR_A, 1, RW, 0},
    {DW_RF_CONF, DW_RF_SAR_B, 1, RW, 0},
    {DW_RF_CONF, DW_RF_STATUS, 4, RO, 0},
    {DW_RF_CONF, DW_LDOTUNE, 5, RW, 0},
    {DW_TX_CAL, DW_TC_SARC, 2, RW, 0},
    {DW_TX_CAL, DW_TC_SARL, 3, RO, 0},
    {DW_TX_CAL, DW_TC_SARW, 2, RO, 0},
    {DW_TX_CAL, 0x08, 1, RW, 0}, /* TC_PG_CTRL */
    {DW_TX_CAL, 0x09, 2, RO, 0}, /* TC_PG_STATUS */
    {DW_TX_CAL, DW_TC_PGDELAY, 1, RW, 0},
    {DW_TX_CAL, 0x0C, 1, RW, 0}, /* TC_PGTEST */
    {DW_FS_CTRL, DW_FS_PLLCFG, 4, RW, 0},
    {DW_FS_CTRL, DW_FS_PLLTUNE, 1, RW, 0},
    {DW_FS_CTRL, DW_FS_XTALT, 1, RW, 0},
    {DW_OTP_IF, DW_OTP_WDAT, 4, RW, 0},
    {DW_OTP_IF, DW_OTP_ADDR, 2, RW, 0},
    {DW_OTP_IF, DW_OTP_CTRL, 2, SRW, 0},
    {DW_OTP_IF, DW_OTP_STAT, 2, RW, 0},
    {DW_OTP_IF, DW_OTP_RDAT, 4, RO, 0},
    {DW_OTP_IF, DW_OTP_SRDAT, 4, RW, 0},
    {DW_OTP_IF, DW_OTP_SF, 1, RW, 0},
    {DW_LDE_IF, DW_LDE_THRESH, 2, RO, 0},
    {DW_LDE_IF, DW_LDE_CFG1, 1, RW, 0},
    {DW_LDE_IF, DW_LDE_PPINDX, 2, RO, 0},
    {DW_LDE_IF, DW_LDE_PPAMPL, 2, RO, 0},
    {DW_LDE_IF, DW_LDE_RXANTD, 2, RW, 0},
    {DW_LDE_IF, DW_LDE_CFG2, 2, RW, 0},
    {DW_LDE_IF, DW_LDE_REPC, 2, RW, 0},
    {DW_PMSC, DW_PMSC_CTRL0, 4, RW, 0},
    {DW_PMSC, DW_PMSC_CTRL1, 4, RW, 0},
    {DW_PMSC, 0x0C, 1, RW, 0}, /* PMSC_SNOZT */
    {DW_PMSC, 0x26, 2, RW, 0}, /* PMSC_TXFSEQ */
    {DW_PMSC, DW_PMSC_LEDC, 4, RW, 0},
};
#define N_REGS (sizeof REGS / sizeof REGS[0])
#define MEM_BYTES 8192u

/* Reset values (chapter 7, each register's "default"): the ones the node must change (2.5.5)
 * and the ones whose reset state matters to it. */
struct reset_value {
    uint8_t file;
    uint16_t sub;
    uint8_t len;
    uint32_t value;
};
static const struct reset_value RESET[] = {
    {DW_DEV_ID, 0, 4, DW_DEV_ID_VALUE},
    {DW_SYS_CFG, 0, 4, DW_SYS_CFG_DEFAULT},
    {DW_TX_FCTRL, 0, 4, 0x0015400Cu},
    {DW_SYS_STATUS, 0, 4, 0x00800002u}, /* CPLOCK, SLP2INIT */
    {DW_CHAN_CTRL, 0, 4, 0x00000055u},
    {DW_TX_POWER, 0, 4, 0x1E080222u},
    {DW_AGC_CTRL, DW_AGC_TUNE1, 2, 0x8870u},
    {DW_DRX_CONF, DW_DRX_TUNE0B, 2, 0x000Au},
    {DW_DRX_CONF, DW_DRX_TUNE1A, 2, 0x0087u},
    {DW_DRX_CONF, DW_DRX_TUNE1B, 2, 0x0064u},
    {DW_DRX_CONF, DW_DRX_TUNE2, 4, 0x311E0035u},
    {DW_DRX_CONF, DW_DRX_SFDTOC, 2, 0x1041u},
    {DW_DRX_CONF, DW_DRX_TUNE4H, 2, 0x0010u},
    {DW_RF_CONF, DW_RF_TXCTRL, 3, 0x1E3DE0u},
    {DW_TX_CAL, DW_TC_PGDELAY, 1, 0xC5u},
    {DW_FS_CTRL, DW_FS_PLLCFG, 4, 0x1F1F1F1Fu},
    {DW_FS_CTRL, DW_FS_PLLTUNE, 1, 0x46u},
    {DW_FS_CTRL, DW_FS_XTALT, 1, 0x70u},
    {DW_LDE_IF, DW_LDE_CFG1, 1, 0x0Cu},
    {DW_LDE_IF, DW_LDE_REPC, 2, 0x4AE0u},
    {DW_PMSC, DW_PMSC_CTRL0, 4, 0xF0300200u},
    {DW_PMSC, DW_PMSC_CTRL1, 4, 0x81020738u},
};

enum op_kind { OP_NONE, OP_TX, OP_RX };

static struct {
    struct dwm_options opt;
    uint8_t mem[MEM_BYTES];
    uint32_t mem_used;
    uint64_t boot_ns;
    uint64_t otp[32];
    /* the transaction in progress */
    int selected;
    uint8_t header[DW_SPI_MAX_HEADER];
    unsigned header_len, header_need;
    int write;
    uint8_t file;
    uint16_t sub;
    uint32_t data_len;
    uint8_t wbuf[DW_ACC_MEM_LEN + 8];
    int txn_bad; /* this transaction already has a violation */
    /* the transceiver */
    enum op_kind op;
    uint64_t op_start, op_done; /* chip units since power-on */
    int op_never;               /* RX without a frame or a timeout: until TRXOFF */
    int op_has_frame;
    struct dwm_frame frame;
    struct radio_expect expect;
    int have_expect;
    int lde_loaded;
    uint64_t lde_load_ns;
    struct dwm_counters counters;
    unsigned violations;
    char first[256];
} M;

/* -- violations ---------------------------------------------------------------------------- */

static void violation(const char *fmt, unsigned a, unsigned b, unsigned c)
{
    M.violations++;
    M.txn_bad = 1;
    if (M.violations == 1) {
        snprintf(M.first, sizeof M.first, fmt, a, b, c);
    }
}

unsigned dwm_violations(void)
{
    return M.violations;
}

const char *dwm_first_violation(void)
{
    return M.first;
}

void dwm_clear_violations(void)
{
    M.violations = 0;
    M.first[0] = 0;
}

const struct dwm_counters *dwm_counters(void)
{
    return &M.counters;
}

/* -- storage ------------------------------------------------------------------------------- */

static struct reg *find(uint8_t file, uint32_t addr)
{
    static struct reg *last; /* transactions walk one register: try the last one found first */
    if (last && last->file == file && addr >= last->sub && addr < (uint32_t)last->sub + last->len) {
        return last;
    }
    for (size_t i = 0; i < N_REGS; i++) {
        struct reg *r = &REGS[i];
        if (r->file == file && addr >= r->sub && addr < (uint32_t)r->sub + r->len) {
            last = r;
            return r;
        }
    }
    return NULL;
}

static int file_known(uint8_t file)
{
    for (size_t i = 0; i < N_REGS; i++) {
        if (REGS[i].file == file) {
            return 1;
        }
    }
    return 0;
}

static uint8_t *bytes(uint8_t file, uint16_t sub)
{
    struct reg *r = find(file, sub);
    return r ? M.mem + r->at + (sub - r->sub) : NULL;
}

static uint64_t get(uint8_t file, uint16_t sub, unsigned n)
{
    const uint8_t *p = bytes(file, sub);
    uint64_t v = 0;
    for (unsigned i = n; i-- > 0;) {
        v = (v << 8) | p[i];
    }
    return v;
}

static void set(uint8_t file, uint16_t sub, uint64_t v, unsigned n)
{
    uint8_t *p = bytes(file, sub);
    for (unsigned i = 0; i < n; i++) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}

int dwm_peek(uint8_t file, uint16_t sub, uint8_t *out, size_t len)
{
    struct reg *r = find(file, sub);
    if (!r || sub + len > (size_t)r->sub + r->len) {
        return -1;
    }
    memcpy(out, bytes(file, sub), len);
    return 0;
}

/* -- time ---------------------------------------------------------------------------------- */

static uint64_t chip_now(void)
{
    uint64_t ns = M.opt.now_ns() - M.boot_ns;
    return ns * DW_TIME_UNITS_PER_US_X10 / 10000u; /* 63.8976 units per ns */
}

static uint64_t units_to_ns(uint64_t units)
{
    return units * 10000u / DW_TIME_UNITS_PER_US_X10;
}

/* The length of a frame on air from its preamble to its last bit, from TX_FCTRL (4.1, table 16:
 * symbols of about 1.0256 us; the PHR at 850 kbps, 110 kbps for that rate). */
static uint64_t frame_units(unsigned payload_bytes, uint64_t *rmarker_units)
{
    uint32_t fctrl = (uint32_t)get(DW_TX_FCTRL, 0, 4);
    unsigned code = (fctrl >> DW_TX_FCTRL_TXPSR_SHIFT) & 0xFu;
    static const unsigned psr[16] = {0, 64, 1024, 4096, 0, 128, 1536, 0, 0, 256, 2048, 0, 0, 512, 0, 0};
    unsigned rate = (fctrl >> DW_TX_FCTRL_TXBR_SHIFT) & 3u;
    unsigned kbps = rate == DW_BR_110K ? 110u : rate == DW_BR_850K ? 850u : 6800u;
    unsigned sfd = kbps == 110 ? 64u : 8u;
    uint64_t shr_ns = (uint64_t)(psr[code] + sfd) * 1026u;
    uint64_t phr_ns = 21u * 1000000u / (kbps == 110 ? 110u : 850u);
    uint64_t data_ns = (uint64_t)(payload_bytes + 2u) * 8u * 1000000u / kbps;
    *rmarker_units = shr_ns * DW_TIME_UNITS_PER_US_X10 / 10000u;
    return (shr_ns + phr_ns + data_ns) * DW_TIME_UNITS_PER_US_X10 / 10000u;
}

/* -- user manual 2.5.5: registers a reception needs changed from their reset values ---------- */

static const struct {
    uint8_t channel;
    uint32_t pllcfg;
} PLLCFG[] = {{1, 0x09000407u}, {2, 0x08400508u}, {3, 0x08401009u}, {4, 0x08400508u}, {5, 0x0800041Du}, {7, 0x0800041Du}};

static void check_radio_setup(void)
{
    uint32_t chan = (uint32_t)get(DW_CHAN_CTRL, 0, 4);
    unsigned tx_chan = chan & 0xFu, rx_chan = (chan >> 4) & 0xFu, prf = (chan >> DW_CHAN_CTRL_RXPRF_SHIFT) & 3u;
    unsigned tx_code = (chan >> DW_CHAN_CTRL_TX_PCODE_SHIFT) & 0x1Fu, rx_code = (chan >> DW_CHAN_CTRL_RX_PCODE_SHIFT) & 0x1Fu;
    uint32_t pll = 0;
    for (size_t i = 0; i < sizeof PLLCFG / sizeof PLLCFG[0]; i++) {
        if (PLLCFG[i].channel == tx_chan) {
            pll = PLLCFG[i].pllcfg;
        }
    }
    if (tx_chan != rx_chan || !pll) {
        violation("CHAN_CTRL: TX channel %u, RX channel %u (7.2.32: both one of 1-5, 7)%.0u", tx_chan, rx_chan, 0);
        return;
    }
    if ((uint32_t)get(DW_FS_CTRL, DW_FS_PLLCFG, 4) != pll) {
        violation("FS_PLLCFG 0x%08X is not channel %u's (7.2.44.3)%.0u", (unsigned)get(DW_FS_CTRL, DW_FS_PLLCFG, 4), tx_chan, 0);
    }
    if (prf != DW_PRF_16M && prf != DW_PRF_64M) {
        violation("CHAN_CTRL RXPRF %u (7.2.32)%.0u%.0u", prf, 0, 0);
        return;
    }
    int p64 = prf == DW_PRF_64M;
    unsigned lo = p64 ? 9u : 1u, hi = p64 ? 24u : 8u;
    if (tx_code != rx_code || rx_code < lo || rx_code > hi) {
        violation("CHAN_CTRL preamble codes TX %u RX %u: not one code of the PRF's range (7.2.32)%.0u", tx_code, rx_code, 0);
    }
    uint32_t fctrl = (uint32_t)get(DW_TX_FCTRL, 0, 4);
    if (((fctrl >> DW_TX_FCTRL_TXPRF_SHIFT) & 3u) != prf) {
        violation("TX_FCTRL TXPRF %u differs from CHAN_CTRL RXPRF %u%.0u", (fctrl >> DW_TX_FCTRL_TXPRF_SHIFT) & 3u, prf, 0);
    }
    /* 2.5.5.1 - 2.5.5.8 */
    unsigned agc1 = (unsigned)get(DW_AGC_CTRL, DW_AGC_TUNE1, 2), tune1a = (unsigned)get(DW_DRX_CONF, DW_DRX_TUNE1A, 2);
    if (agc1 != (p64 ? 0x889Bu : 0x8870u) || tune1a != (p64 ? 0x008Du : 0x0087u)) {
        violation("AGC_TUNE1 0x%04X / DRX_TUNE1a 0x%04X do not suit PRF code %u (2.5.5.1, 2.5.5.3)", agc1, tune1a, prf);
    }
    if ((uint32_t)get(DW_AGC_CTRL, DW_AGC_TUNE2, 4) != 0x2502A907u) {
        violation("AGC_TUNE2 0x%08X left at another value than 0x2502A907 (2.5.5.2)%.0u%.0u",
                  (unsigned)get(DW_AGC_CTRL, DW_AGC_TUNE2, 4), 0, 0);
    }
    static const unsigned pac_of_psr[16] = {0, 8, 32, 64, 0, 8, 64, 0, 0, 16, 64, 0, 0, 16, 0, 0};
    static const uint32_t tune2[4][2] = {{0x311A002Du, 0x313B006Bu}, {0x331A0052u, 0x333B00BEu},
                                         {0x351A009Au, 0x353B015Eu}, {0x371A011Du, 0x373B0296u}};
    unsigned pac = pac_of_psr[(fctrl >> DW_TX_FCTRL_TXPSR_SHIFT) & 0xFu];
    unsigned pi = pac == 8 ? 0 : pac == 16 ? 1 : pac == 32 ? 2 : 3;
    if ((uint32_t)get(DW_DRX_CONF, DW_DRX_TUNE2, 4) != tune2[pi][p64]) {
        violation("DRX_TUNE2 0x%08X is not the value for PAC %u at PRF code %u (2.5.5.5)",
                  (unsigned)get(DW_DRX_CONF, DW_DRX_TUNE2, 4), pac, prf);
    }
    if (get(DW_LDE_IF, DW_LDE_CFG1, 1) != 0x6Du || get(DW_LDE_IF, DW_LDE_CFG2, 2) != (p64 ? 0x0607u : 0x1607u)) {
        violation("LDE_CFG1 0x%02X / LDE_CFG2 0x%04X not set for PRF code %u (2.5.5.4, 2.5.5.6)",
                  (unsigned)get(DW_LDE_IF, DW_LDE_CFG1, 1), (unsigned)get(DW_LDE_IF, DW_LDE_CFG2, 2), prf);
    }
}

/* -- the transceiver ------------------------------------------------------------------------ */

static void status_set(uint32_t bits)
{
    set(DW_SYS_STATUS, 0, get(DW_SYS_STATUS, 0, 4) | bits, 4);
}

/* CRC-16 of IEEE 802.15.4 (the FCS the chip appends and checks): poly 0x1021 reflected, init 0 */
static uint16_t fcs16(const uint8_t *b, size_t n)
{
    uint16_t c = 0;
    for (size_t i = 0; i < n; i++) {
        c ^= b[i];
        for (int k = 0; k < 8; k++) {
            c = (uint16_t)(c & 1u ? (c >> 1) ^ 0x8408u : c >> 1);
        }
    }
    return c;
}

/* Deterministic accumulator noise outside the served window, of the link's STD_NOISE scale. */
static int16_t noise(uint32_t *state, uint16_t scale)
{
    *state ^= *state << 13;
    *state ^= *state >> 17;
    *state ^= *state << 5;
    int32_t span = 2 * (int32_t)scale + 1;
    return (int16_t)((int32_t)(*state % (uint32_t)span) - scale);
}

static void fill_accumulator(const struct dwm_frame *f)
{
    uint8_t *acc = bytes(DW_ACC_MEM, 0);
    uint32_t state = 0x9E3779B9u ^ ((uint32_t)M.expect.superframe_seq * 2654435761u) ^
                     ((uint32_t)M.expect.tx_node << 8) ^ M.expect.rx_node;
    for (unsigned tap = 0; tap < DW_ACC_TAPS_64MHZ; tap++) {
        uint8_t *p = acc + tap * DW_ACC_TAP_BYTES;
        if (tap >= f->window_start_tap && tap < (unsigned)f->window_start_tap + f->n_taps) {
            memcpy(p, f->taps + (tap - f->window_start_tap) * DW_ACC_TAP_BYTES, DW_ACC_TAP_BYTES);
            continue;
        }
        int16_t re = noise(&state, f->std_noise), im = noise(&state, f->std_noise);
        p[0] = (uint8_t)re;
        p[1] = (uint8_t)((uint16_t)re >> 8);
        p[2] = (uint8_t)im;
        p[3] = (uint8_t)((uint16_t)im >> 8);
    }
}

static int lde_runs(void)
{
    return M.lde_loaded && (get(DW_PMSC, DW_PMSC_CTRL1, 4) & DW_PMSC_CTRL1_LDERUNE);
}

static void complete(void)
{
    uint64_t rmarker;
    if (M.op == OP_TX) {
        uint32_t fctrl = (uint32_t)get(DW_TX_FCTRL, 0, 4);
        unsigned len = fctrl & DW_TX_FCTRL_TFLEN_MASK;
        frame_units(len >= 2 ? len - 2u : 0u, &rmarker);
        set(DW_TX_TIME, 0, (M.op_start + rmarker) & DW_TIME_MASK, 5);
        status_set(DW_STATUS_TX_ALL);
        M.counters.tx_frames++;
    } else if (!M.op_has_frame) {
        status_set(DW_STATUS_RXRFTO);
        M.counters.rx_timeouts++;
    } else if (M.frame.lost) {
        status_set(DW_STATUS_RXPRD | DW_STATUS_RXSFDD | DW_STATUS_RXPHE);
        M.counters.rx_lost++;
    } else {
        const struct dwm_frame *f = &M.frame;
        frame_units(f->payload_len, &rmarker);
        uint32_t fctrl = (uint32_t)get(DW_TX_FCTRL, 0, 4);
        uint32_t chan = (uint32_t)get(DW_CHAN_CTRL, 0, 4);
        uint32_t finfo = ((uint32_t)(f->payload_len + 2u) & DW_RX_FINFO_RXFLEN_MASK) |
                         (((fctrl >> DW_TX_FCTRL_TXBR_SHIFT) & 3u) << 13) |
                         (((chan >> DW_CHAN_CTRL_RXPRF_SHIFT) & 3u) << 16) |
                         (((uint32_t)f->rxpacc & DW_RX_FINFO_RXPACC_MASK) << DW_RX_FINFO_RXPACC_SHIFT);
        set(DW_RX_FINFO, 0, finfo, 4);
        uint8_t *buf = bytes(DW_RX_BUFFER, 0);
        memcpy(buf, f->payload, f->payload_len);
        uint16_t fcs = fcs16(f->payload, f->payload_len);
        buf[f->payload_len] = (uint8_t)fcs;
        buf[f->payload_len + 1u] = (uint8_t)(fcs >> 8);
        int lde = lde_runs();
        uint64_t stamp = (M.op_start + rmarker) & DW_TIME_MASK;
        set(DW_RX_TIME, DW_RX_TIME_RX_STAMP, stamp, 5);
        set(DW_RX_TIME, DW_RX_TIME_FP_INDEX, lde ? f->fp_index : 0u, 2);
        set(DW_RX_TIME, DW_RX_TIME_FP_AMPL1, f->fp_ampl1, 2);
        set(DW_RX_TIME, DW_RX_TIME_RX_RAWST, stamp & ~0x1FFull, 5);
        set(DW_RX_FQUAL, DW_RX_FQUAL_STD_NOISE, f->std_noise, 2);
        set(DW_RX_FQUAL, DW_RX_FQUAL_FP_AMPL2, f->fp_ampl2, 2);
        set(DW_RX_FQUAL, DW_RX_FQUAL_FP_AMPL3, f->fp_ampl3, 2);
        set(DW_RX_FQUAL, DW_RX_FQUAL_CIR_PWR, f->cir_pwr, 2);
        set(DW_DRX_CONF, DW_RXPACC_NOSAT, f->rxpacc_nosat, 2);
        set(DW_LDE_IF, DW_LDE_THRESH, f->lde_threshold, 2);
        fill_accumulator(f);
        status_set(DW_STATUS_RXPRD | DW_STATUS_RXSFDD | DW_STATUS_RXPHD | DW_STATUS_RXDFR | DW_STATUS_RXFCG |
                   (lde ? DW_STATUS_LDEDONE : DW_STATUS_LDEERR));
        M.counters.rx_frames++;
    }
    M.op = OP_NONE;
}

static void advance(void)
{
    if (M.op != OP_NONE && !M.op_never && chip_now() >= M.op_done) {
        complete();
    }
}

/* A delayed start: the time DX_TIME names, or HPDWARN when it is more than half the 17.2 s
 * period away, i.e. already past (7.2.17); the operation then waits for good (until TRXOFF). */
static int start_time(int delayed, uint64_t *start)
{
    uint64_t now = chip_now();
    if (!delayed) {
        *start = now;
        return 0;
    }
    uint64_t dx = get(DW_DX_TIME, 0, 5) & ~((1ull << DW_DX_TIME_IGNORED_BITS) - 1u);
    uint64_t delta = (dx - now) & DW_TIME_MASK;
    if (delta >= (1ull << 39)) {
        status_set(DW_STATUS_HPDWARN);
        return -1;
    }
    *start = now + delta;
    return 0;
}

static void start_tx(int delayed)
{
    check_radio_setup();
    uint64_t start, rmarker;
    M.op = OP_TX;
    M.op_never = start_time(delayed, &start) != 0;
    uint32_t len = (uint32_t)get(DW_TX_FCTRL, 0, 4) & DW_TX_FCTRL_TFLEN_MASK;
    M.op_start = start;
    M.op_done = start + frame_units(len >= 2 ? len - 2u : 0u, &rmarker);
}

static void start_rx(int delayed)
{
    check_radio_setup();
    uint64_t start, rmarker;
    M.op = OP_RX;
    M.op_never = start_time(delayed, &start) != 0;
    M.op_start = start;
    M.op_has_frame = M.have_expect && M.opt.air && M.opt.air(M.opt.air_ctx, &M.expect, &M.frame) == 0;
    M.have_expect = 0;
    if (M.op_has_frame) {
        M.op_done = start + frame_units(M.frame.payload_len, &rmarker);
    } else if (get(DW_SYS_CFG, 0, 4) & DW_SYS_CFG_RXWTOE) {
        uint64_t fwto_ns = get(DW_RX_FWTO, 0, 2) * DW_FWTO_UNIT_NS_X10 / 10u;
        M.op_done = start + fwto_ns * DW_TIME_UNITS_PER_US_X10 / 10000u;
    } else {
        M.op_never = 1; /* no frame wait timeout: it listens until TRXOFF */
    }
}

/* -- writes with side effects -------------------------------------------------------------- */

static void write_sys_ctrl(uint32_t v)
{
    if (v & DW_SYS_CTRL_TRXOFF) {
        M.op = OP_NONE;
    }
    int tx = (v & DW_SYS_CTRL_TXSTRT) != 0, rx = (v & DW_SYS_CTRL_RXENAB) != 0;
    if (tx && rx) {
        violation("SYS_CTRL 0x%08X starts TX and RX at once (7.2.15)%.0u%.0u", v, 0, 0);
        return;
    }
    if ((tx || rx) && M.op != OP_NONE) {
        violation("SYS_CTRL 0x%08X starts the transceiver while it is busy (TRXOFF first, 7.2.15)%.0u%.0u", v, 0, 0);
        return;
    }
    if (tx) {
        start_tx((v & DW_SYS_CTRL_TXDLYS) != 0);
    } else if (rx) {
        start_rx((v & DW_SYS_CTRL_RXDLYE) != 0);
    }
}

static void write_otp_ctrl(uint32_t v)
{
    if (v & DW_OTP_CTRL_LDELOAD) { /* 2.5.5.10: only with PMSC_CTRL0 = 0x0301 (system clock on XTI) */
        unsigned pmsc = (unsigned)get(DW_PMSC, DW_PMSC_CTRL0, 2);
        if (pmsc != DW_PMSC_CTRL0_LDE_LOAD) {
            violation("LDELOAD with PMSC_CTRL0 0x%04X, not 0x%04X (2.5.5.10)%.0u", pmsc, DW_PMSC_CTRL0_LDE_LOAD, 0);
        } else {
            M.lde_loaded = 1;
            M.lde_load_ns = M.opt.now_ns();
            M.counters.lde_loads++;
        }
    }
    if ((v & (DW_OTP_CTRL_OTPREAD | DW_OTP_CTRL_OTPRDEN)) == (DW_OTP_CTRL_OTPREAD | DW_OTP_CTRL_OTPRDEN)) {
        unsigned addr = (unsigned)get(DW_OTP_IF, DW_OTP_ADDR, 2) & 0x7FFu;
        set(DW_OTP_IF, DW_OTP_RDAT, addr < 32 ? M.otp[addr] : 0u, 4);
    }
    set(DW_OTP_IF, DW_OTP_CTRL, v & DW_OTP_CTRL_OTPRDEN, 2); /* OTPREAD and LDELOAD clear themselves */
}

static void after_write(uint8_t file, uint16_t sub, uint32_t n)
{
    if (file == DW_SYS_CTRL) {
        uint32_t v = (uint32_t)get(DW_SYS_CTRL, 0, 4);
        set(DW_SYS_CTRL, 0, 0, 4); /* self-clearing */
        write_sys_ctrl(v);
    } else if (file == DW_OTP_IF && sub <= DW_OTP_CTRL && sub + n > DW_OTP_CTRL) {
        write_otp_ctrl((uint32_t)get(DW_OTP_IF, DW_OTP_CTRL, 2));
    } else if (file == DW_TX_CAL && sub == DW_TC_SARC && (get(DW_TX_CAL, DW_TC_SARC, 1) & DW_TC_SARC_CTRL)) {
        /* 6.4: LVBAT and LTEMP from what the SAR measures, against the OTP calibration */
        int vbat = M.opt.otp_vbat_3v3 + (M.opt.supply_mv - 3300) * 173 / 1000;
        int temp = M.opt.otp_temp_23c + (M.opt.temperature_cdeg - 2300) / 114;
        set(DW_TX_CAL, DW_TC_SARL, (uint32_t)(vbat & 0xFF) | ((uint32_t)(temp & 0xFF) << 8), 3);
    }
}

static void apply_write(void)
{
    uint32_t n = M.data_len;
    if (M.file == DW_SYS_STATUS) { /* write 1 to clear (7.2.17) */
        for (uint32_t i = 0; i < n; i++) {
            bytes(DW_SYS_STATUS, (uint16_t)(M.sub + i))[0] &= (uint8_t)~M.wbuf[i];
        }
        return;
    }
    if (M.file == DW_PMSC && M.sub <= DW_PMSC_CTRL0 + 1u && M.lde_loaded &&
        M.opt.now_ns() - M.lde_load_ns < (uint64_t)DW_LDE_LOAD_WAIT_US * 1000u) {
        violation("PMSC_CTRL0 written %u us after LDELOAD, before the %u us the load takes (2.5.5.10)%.0u",
                  (unsigned)((M.opt.now_ns() - M.lde_load_ns) / 1000u), DW_LDE_LOAD_WAIT_US, 0);
    }
    for (uint32_t i = 0; i < n; i++) {
        bytes(M.file, (uint16_t)(M.sub + i))[0] = M.wbuf[i];
    }
    after_write(M.file, M.sub, n);
}

/* -- SPI ------------------------------------------------------------------------------------- */

void dwm_select(int low)
{
    if (low) {
        M.selected = 1;
        M.header_len = 0;
        M.header_need = 1;
        M.data_len = 0;
        M.txn_bad = 0;
        advance();
        set(DW_SYS_TIME, 0, chip_now() & DW_TIME_MASK & ~0x1FFull, 5); /* low 9 bits always 0 (7.2.8) */
        M.counters.transactions++;
        return;
    }
    if (!M.selected) {
        return;
    }
    M.selected = 0;
    if (M.header_len < M.header_need) {
        if (M.header_len) {
            violation("a transaction of %u header octets, %u needed (2.2.1.2)%.0u", M.header_len, M.header_need, 0);
        }
        return;
    }
    if (M.file == DW_ACC_MEM && !M.write && !M.txn_bad) {
        M.counters.acc_reads++;
        /* 7.2.38: one dummy octet, then whole taps of 4 octets from a tap boundary */
        if (M.data_len < 1 + DW_ACC_TAP_BYTES || (M.data_len - 1u) % DW_ACC_TAP_BYTES || M.sub % DW_ACC_TAP_BYTES) {
            violation("accumulator read of %u octets at offset %u: not the dummy octet plus whole taps (7.2.38)%.0u",
                      M.data_len, M.sub, 0);
        }
    }
    if (M.write && !M.txn_bad) {
        apply_write();
    }
}

static void header_byte(uint8_t b)
{
    M.header[M.header_len++] = b;
    if (M.header_len == 1) {
        M.write = (b & DW_SPI_WRITE) != 0;
        M.file = b & DW_SPI_FILE_MASK;
        M.sub = 0;
        M.header_need = (b & DW_SPI_SUB_INDEX) ? 2u : 1u;
    } else if (M.header_len == 2) {
        M.sub = b & DW_SPI_SUB_LOW_MASK;
        if (b & DW_SPI_EXTENDED) {
            M.header_need = 3;
        }
    } else {
        M.sub = (uint16_t)(M.sub | ((uint16_t)b << 7));
    }
    if (M.header_len == M.header_need && !file_known(M.file)) {
        violation("register file 0x%02X is reserved or not modelled (7.1, table 22)%.0u%.0u", M.file, 0, 0);
    }
}

/* One data octet of the transaction at position `k`; returns the octet the chip shifts out. */
static uint8_t data_byte(uint32_t k, uint8_t in)
{
    uint32_t addr = M.sub + k;
    if (M.file == DW_ACC_MEM && !M.write) {
        if (k == 0) {
            /* the dummy octet: not accumulator data */
            uint32_t pmsc = (uint32_t)get(DW_PMSC, DW_PMSC_CTRL0, 4);
            if ((pmsc & (DW_PMSC_CTRL0_FACE | DW_PMSC_CTRL0_AMCE)) != (DW_PMSC_CTRL0_FACE | DW_PMSC_CTRL0_AMCE) ||
                (pmsc & DW_PMSC_CTRL0_RXCLKS_MASK) != DW_PMSC_CTRL0_RXCLKS_PLL) {
                violation("accumulator read with PMSC_CTRL0 0x%08X: FACE, AMCE and RXCLKS = PLL needed (7.2.38)%.0u%.0u",
                          pmsc, 0, 0);
            }
            return 0x5A;
        }
        addr -= DW_ACC_DUMMY_BYTES;
    }
    if (M.txn_bad) {
        return 0;
    }
    struct reg *r = find(M.file, addr);
    if (!r) {
        violation("octet 0x%X of register file 0x%02X: beyond the file or reserved (transaction at sub-address 0x%X)",
                  addr, M.file, M.sub);
        return 0;
    }
    uint8_t *p = M.mem + r->at + (addr - r->sub);
    if (M.write) {
        if (r->access == RO) {
            violation("write to read-only register 0x%02X:%02X (octet 0x%X)", r->file, r->sub, addr);
            return 0;
        }
        if (k < sizeof M.wbuf) {
            M.wbuf[k] = in;
        }
        return 0;
    }
    if (r->access == WO) {
        violation("read of write-only register 0x%02X:%02X (octet 0x%X)", r->file, r->sub, addr);
        return 0;
    }
    return *p;
}

void dwm_xfer(const uint8_t *tx, uint8_t *rx, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint8_t in = tx ? tx[i] : 0u, out = 0;
        if (!M.selected) {
            violation("SPI octets with chip select high%.0u%.0u%.0u", 0, 0, 0);
        } else if (M.header_len < M.header_need) {
            header_byte(in);
        } else {
            out = data_byte(M.data_len, in);
            M.data_len++;
        }
        if (rx) {
            rx[i] = out;
        }
    }
}

/* -- life cycle ------------------------------------------------------------------------------ */

void dwm_reset(void)
{
    memset(M.mem, 0, sizeof M.mem);
    for (size_t i = 0; i < sizeof RESET / sizeof RESET[0]; i++) {
        set(RESET[i].file, RESET[i].sub, RESET[i].value, RESET[i].len);
    }
    set(DW_EUI, 0, M.opt.eui64, 8); /* loaded from OTP words 0 and 1 at power-on (7.2.3) */
    M.op = OP_NONE;
    M.lde_loaded = 0;
    M.lde_load_ns = 0;
    M.have_expect = 0;
    M.selected = 0;
}

void dwm_init(const struct dwm_options *o)
{
    memset(&M, 0, sizeof M);
    M.opt = *o;
    uint32_t at = 0;
    for (size_t i = 0; i < N_REGS; i++) {
        REGS[i].at = at;
        at += REGS[i].len;
    }
    M.mem_used = at; /* < MEM_BYTES */
    M.otp[DW_OTP_EUI_LOW] = (uint32_t)o->eui64;
    M.otp[DW_OTP_EUI_HIGH] = (uint32_t)(o->eui64 >> 32);
    M.otp[DW_OTP_VBAT_3V3] = o->otp_vbat_3v3;
    M.otp[DW_OTP_TEMP_23C] = o->otp_temp_23c;
    M.boot_ns = o->now_ns();
    dwm_reset();
}

int dwm_irq(void)
{
    advance();
    uint32_t status = (uint32_t)get(DW_SYS_STATUS, 0, 4), mask = (uint32_t)get(DW_SYS_MASK, 0, 4);
    return (status & mask) != 0;
}

uint64_t dwm_next_event_ns(void)
{
    if (M.op == OP_NONE || M.op_never) {
        return 0;
    }
    return M.boot_ns + units_to_ns(M.op_done) + 1u;
}

void dwm_expect(const struct radio_expect *e)
{
    M.expect = *e;
    M.have_expect = 1;
}
