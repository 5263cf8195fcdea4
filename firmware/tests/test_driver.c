/* The DW1000 driver against the register-level model: the SPI headers, the initialisation (device
 * id, LDE microcode), every CONFIG the protocol allows with its tuning registers, delayed TX and
 * RX, a reception's registers and accumulator window; and the model refusing what the user
 * manual does not allow, transaction by transaction. */
#include <string.h>

#include "board.h"
#include "check.h"
#include "dw1000.h"
#include "rig.h"

CHECK_GLOBALS;

static void expect_violation(const char *what, const char *needle)
{
    CHECK(dwm_violations() == 1, "%s: %u violations, 1 expected", what, dwm_violations());
    CHECK(strstr(dwm_first_violation(), needle) != NULL, "%s: the model said \"%s\"", what, dwm_first_violation());
    dwm_clear_violations();
}

static void test_headers(void)
{
    uint8_t h[3];
    CHECK(dw_header(h, DW_DEV_ID, 0, 0) == 1 && h[0] == 0x00, "read 0x00: one octet 0x00");
    CHECK(dw_header(h, DW_SYS_CTRL, 0, 1) == 1 && h[0] == 0x8D, "write 0x0D: 0x8D");
    CHECK(dw_header(h, DW_AGC_CTRL, DW_AGC_TUNE1, 0) == 2 && h[0] == 0x63 && h[1] == 0x04, "0x23:04 read: 63 04");
    CHECK(dw_header(h, DW_DRX_CONF, 0x7F, 1) == 2 && h[0] == 0xE7 && h[1] == 0x7F, "0x27:7F write: E7 7F");
    CHECK(dw_header(h, DW_LDE_IF, DW_LDE_CFG2, 1) == 3 && h[0] == 0xEE && h[1] == 0x86 && h[2] == 0x30,
          "0x2E:1806 write: EE 86 30 (user manual figure 6)");
    CHECK(dw_header(h, DW_ACC_MEM, 0x80, 0) == 3 && h[0] == 0x65 && h[1] == 0x80 && h[2] == 0x01, "0x25:0080: 65 80 01");
}

static void test_init(void)
{
    rig_init();
    uint32_t id;
    uint64_t eui;
    CHECK_EQ(dw_init(&id, &eui), 0);
    CHECK_EQ(id, PCC_DW1000_DEVICE_ID);
    CHECK_EQ(eui, 0x00DECA0000000042ull);
    CHECK_EQ(dwm_counters()->lde_loads, 1);
    CHECK_EQ(dwm_violations(), 0);
    int16_t t;
    uint16_t mv;
    dw_sensors(&t, &mv);
    CHECK(t >= 2200 && t <= 2400 && mv >= 3290 && mv <= 3310, "SAR: %d cdeg, %u mV (model: 2300, 3300)", t, mv);
    CHECK_EQ(dwm_violations(), 0);
}

/* A reception under `c`: the model refuses it if a register 2.5.5 names is not set for it. */
static int receive_with(const struct dw_config *c)
{
    dw_configure(c);
    rig_link_default(1, 2);
    struct radio_expect e = {.tx_node = 1, .rx_node = 2, .superframe_seq = 5};
    dwm_expect(&e);
    uint64_t now = dw_sys_time();
    CHECK_EQ(dw_rx_at(dw_time_add_us(now, 300), 2000), 0);
    rig_ns += 20000000u;
    uint32_t st = dw_status();
    dw_trx_off();
    return (st & DW_STATUS_RXFCG) != 0;
}

static void test_every_config(void)
{
    static const uint8_t channels[] = {1, 2, 3, 4, 5, 7};
    static const uint16_t preambles[] = {64, 128, 256, 512, 1024, 1536, 2048, 4096};
    static const uint16_t rates[] = {110, 850, 6800};
    unsigned n = 0, good = 0;
    for (unsigned ch = 0; ch < 6; ch++) {
        for (unsigned prf = 16; prf <= 64; prf += 48) {
            for (unsigned p = 0; p < 8; p++) {
                for (unsigned r = 0; r < 3; r++) {
                    for (uint8_t sfd = 0; sfd < 2; sfd++) {
                        struct dw_config c = {.channel = channels[ch], .prf_mhz = (uint8_t)prf, .preamble_length = preambles[p],
                                              .data_rate_kbps = rates[r], .preamble_code = (uint8_t)(prf == 16 ? 1 + (n % 8) : 9 + (n % 16)),
                                              .sfd_mode = sfd};
                        good += (unsigned)receive_with(&c);
                        n++;
                        if (dwm_violations()) {
                            CHECK(0, "channel %u PRF %u preamble %u %u kbps SFD %u: %s", c.channel, prf, c.preamble_length,
                                  c.data_rate_kbps, sfd, dwm_first_violation());
                            dwm_clear_violations();
                        }
                    }
                }
            }
        }
    }
    CHECK(good == n, "%u of %u configurations received the frame", good, n);
    /* the project's setting, register by register (user manual 7.2.32, 7.2.10, 7.2.40.5) */
    struct dw_config project = {.channel = 3, .prf_mhz = 64, .preamble_length = 128, .data_rate_kbps = 6800,
                                .preamble_code = 9, .sfd_mode = 0};
    dw_configure(&project);
    uint8_t b[4];
    dwm_peek(DW_CHAN_CTRL, 0, b, 4);
    CHECK_EQ(pcc_get_u32(b), 3u | (3u << 4) | (2u << 18) | (9u << 22) | (9u << 27));
    dwm_peek(DW_TX_FCTRL, 0, b, 4);
    CHECK_EQ(pcc_get_u32(b) & ~0x7Fu, (2u << 13) | (1u << 15) | (2u << 16) | (5u << 18));
    dwm_peek(DW_DRX_CONF, DW_DRX_TUNE2, b, 4);
    CHECK_EQ(pcc_get_u32(b), 0x313B006Bu);
    dwm_peek(DW_LDE_IF, DW_LDE_REPC, b, 2);
    CHECK_EQ(pcc_get_u16(b), 0x28F4);
    dwm_peek(DW_DRX_CONF, DW_DRX_SFDTOC, b, 2);
    CHECK_EQ(pcc_get_u16(b), 128 + 1 + 8 - 8);
}

static void test_tx_and_rx(void)
{
    rig_init();
    uint32_t id;
    uint64_t eui;
    dw_init(&id, &eui);
    struct dw_config c = {.channel = 3, .prf_mhz = 64, .preamble_length = 128, .data_rate_kbps = 6800, .preamble_code = 9};
    dw_configure(&c);
    /* delayed TX: the frame leaves at DX_TIME, not before */
    uint8_t blink[NODE_BLINK_BYTES];
    node_blink(2, 77, blink);
    uint64_t t0 = dw_sys_time();
    uint64_t at = dw_time_add_us(t0, 3000);
    CHECK_EQ(dw_tx_at(at, blink, sizeof blink), 0);
    rig_ns += 2900000u;
    CHECK(!(dw_status() & DW_STATUS_TXFRS), "TX done before its DX_TIME");
    rig_ns += 400000u;
    CHECK(dw_status() & DW_STATUS_TXFRS, "TX not done 300 us after its DX_TIME");
    uint64_t tx_time = dw_read40(DW_TX_TIME, 0);
    uint64_t dx = at & ~0x1FFull;
    CHECK(tx_time > dx && tx_time - dx < 64000u * 200u, "TX_STAMP %llu vs DX_TIME %llu", (unsigned long long)tx_time,
          (unsigned long long)dx);
    dw_clear_status(DW_STATUS_TX_ALL);
    /* a delayed TX whose time has passed: HPDWARN, cancelled */
    CHECK_EQ(dw_tx_at(dw_time_add_us(dw_sys_time(), 0) - 64000u, blink, sizeof blink), -1);

    /* a reception: every register CIR_REPORT carries, and the window after the dummy octet */
    rig_link_default(0, 4);
    struct rig_link *l = &rig_air[0][4];
    struct radio_expect e = {.tx_node = 0, .rx_node = 4, .superframe_seq = 9};
    dwm_expect(&e);
    CHECK_EQ(dw_rx_at(dw_time_add_us(dw_sys_time(), 500), 1400), 0);
    rig_ns += 1000000u;
    CHECK(dw_status() & DW_STATUS_RXFCG, "no RXFCG");
    struct radio_diag d;
    uint8_t taps[RIG_TAPS * 4];
    radio_read_report(&d, RIG_TAPS, 5, taps);
    CHECK_EQ(d.fp_index, l->frame.fp_index);
    CHECK_EQ(d.fp_ampl1, l->frame.fp_ampl1);
    CHECK_EQ(d.fp_ampl2, l->frame.fp_ampl2);
    CHECK_EQ(d.fp_ampl3, l->frame.fp_ampl3);
    CHECK_EQ(d.cir_pwr, l->frame.cir_pwr);
    CHECK_EQ(d.rxpacc, l->frame.rxpacc);
    CHECK_EQ(d.rxpacc_nosat, l->frame.rxpacc_nosat);
    CHECK_EQ(d.std_noise, l->frame.std_noise);
    CHECK_EQ(d.lde_threshold, l->frame.lde_threshold);
    CHECK_EQ(d.window_start_tap, (l->frame.fp_index >> 6) - 5u);
    CHECK_EQ(d.flags, 0);
    CHECK(memcmp(taps, l->taps, sizeof taps) == 0, "the window is not the accumulator's taps (dummy octet kept?)");
    uint8_t frame[16];
    CHECK_EQ(radio_read_frame(frame, sizeof frame), NODE_BLINK_BYTES);
    node_blink(0, 9, blink);
    CHECK(memcmp(frame, blink, NODE_BLINK_BYTES) == 0, "RX_BUFFER does not hold node 0's blink of superframe 9");
    /* the window clipped at the accumulator's end (PROTOCOL.md 3.5) */
    radio_read_report(&d, RIG_TAPS, 0, taps);
    CHECK_EQ(d.window_start_tap, l->frame.fp_index >> 6);
    l->frame.fp_index = 1010u * 64u;
    dw_trx_off();
    dwm_expect(&e);
    dw_rx_at(dw_time_add_us(dw_sys_time(), 500), 1400);
    rig_ns += 1000000u;
    radio_read_report(&d, RIG_TAPS, 5, taps);
    CHECK_EQ(d.window_start_tap, DW_ACC_TAPS_64MHZ - RIG_TAPS);
    /* a lost frame and an empty slot: RX errors */
    dw_trx_off();
    l->lost = 1;
    dwm_expect(&e);
    dw_rx_at(dw_time_add_us(dw_sys_time(), 500), 1400);
    rig_ns += 3000000u;
    CHECK(dw_status() & DW_STATUS_RXPHE, "a lost frame is not a PHY header error");
    dw_trx_off();
    dw_rx_at(dw_time_add_us(dw_sys_time(), 500), 1400);
    rig_ns += 3000000u;
    CHECK(dw_status() & DW_STATUS_RXRFTO, "an empty slot does not time out");
    dw_trx_off();
    CHECK_EQ(dwm_violations(), 0);
}

static void raw(const uint8_t *tx, size_t n, uint8_t *rx)
{
    board_spi_begin();
    board_spi_xfer(tx, rx, n);
    board_spi_end();
}

static void test_model_refuses(void)
{
    rig_init();
    uint32_t id;
    uint64_t eui;
    dw_init(&id, &eui);
    dwm_clear_violations();
    uint8_t rx[64];
    dw_write32(DW_DEV_ID, 0, 0x12345678u);
    expect_violation("write to DEV_ID", "read-only");
    dw_write16(DW_DRX_CONF, DW_RXPACC_NOSAT, 1);
    expect_violation("write to RXPACC_NOSAT", "read-only");
    dw_read32(DW_TX_BUFFER, 0);
    expect_violation("read of TX_BUFFER", "write-only");
    uint8_t eight[8];
    dw_read(DW_SYS_TIME, 0, eight, 8);
    expect_violation("8 octets of the 5-octet SYS_TIME", "beyond the file");
    dw_read(DW_AGC_CTRL, 0x06, eight, 2);
    expect_violation("reserved octets of AGC_CTRL", "reserved");
    dw_read32(0x07, 0);
    expect_violation("reserved register file 0x07", "reserved");
    /* the accumulator: clocks on, the dummy octet accounted for, whole taps */
    uint8_t hdr_acc[64] = {DW_ACC_MEM};
    uint16_t pmsc = dw_read16(DW_PMSC, DW_PMSC_CTRL0);
    raw(hdr_acc, 1 + 4 * 8, rx);
    expect_violation("accumulator read with its clocks off", "PMSC_CTRL0");
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, (uint16_t)(pmsc | DW_PMSC_CTRL0_FACE | DW_PMSC_CTRL0_AMCE | DW_PMSC_CTRL0_RXCLKS_PLL));
    raw(hdr_acc, 1 + 4 * 8, rx); /* 32 data octets: the dummy not accounted for */
    expect_violation("accumulator read of 4N octets", "dummy octet");
    raw(hdr_acc, 1 + 4 * 8 + 1, rx); /* the dummy octet and 8 taps: allowed */
    CHECK_EQ(dwm_violations(), 0);
    CHECK_EQ(rx[1], 0x5A); /* what the model sends as the dummy */
    uint8_t hdr_odd[3] = {DW_ACC_MEM | DW_SPI_SUB_INDEX, 0x02, 0};
    uint8_t big[3 + 1 + 8];
    memset(big, 0, sizeof big);
    memcpy(big, hdr_odd, 2);
    raw(big, 2 + 1 + 8, rx);
    expect_violation("accumulator read from the middle of a tap", "not the dummy octet plus whole taps");
    /* the LDE microcode only loads with the system clock on XTI (2.5.5.10) */
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, DW_PMSC_CTRL0_LDE_DONE);
    dw_write16(DW_OTP_IF, DW_OTP_CTRL, DW_OTP_CTRL_LDELOAD);
    expect_violation("LDELOAD on the PLL clock", "LDELOAD");
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, DW_PMSC_CTRL0_LDE_LOAD);
    dw_write16(DW_OTP_IF, DW_OTP_CTRL, DW_OTP_CTRL_LDELOAD);
    dw_write16(DW_PMSC, DW_PMSC_CTRL0, DW_PMSC_CTRL0_LDE_DONE); /* without the 150 us wait */
    expect_violation("PMSC_CTRL0 changed during the LDE load", "before the 150 us");
    /* a reception with the reset value of a register 2.5.5 says to change */
    struct dw_config c = {.channel = 5, .prf_mhz = 64, .preamble_length = 128, .data_rate_kbps = 6800, .preamble_code = 9};
    dw_configure(&c);
    dw_write16(DW_AGC_CTRL, DW_AGC_TUNE1, 0x8870); /* the 16 MHz value at 64 MHz */
    dw_rx_at(dw_time_add_us(dw_sys_time(), 500), 1000);
    expect_violation("AGC_TUNE1 for the wrong PRF", "AGC_TUNE1");
    dw_trx_off();
    /* TX and RX at once */
    dw_write16(DW_SYS_CTRL, 0, (uint16_t)(DW_SYS_CTRL_TXSTRT | DW_SYS_CTRL_RXENAB));
    expect_violation("TXSTRT with RXENAB", "at once");
    /* a header cut short */
    uint8_t two[1] = {DW_AGC_CTRL | DW_SPI_SUB_INDEX};
    raw(two, 1, rx);
    expect_violation("a header without its sub-index octet", "header octets");
}

int main(void)
{
    test_headers();
    test_init();
    test_every_config();
    test_tx_and_rx();
    test_model_refuses();
    return CHECK_DONE("test_driver");
}
