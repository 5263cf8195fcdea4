/* The test rig (rig.h). */
#include "rig.h"

#include <string.h>

#include "board_host.h"

uint64_t rig_ns = 1000000000ull;
struct rig_link rig_air[RIG_MAX_NODES][RIG_MAX_NODES];
struct rig_msg rig_out[RIG_MAX_OUT];
unsigned rig_n_out;

static uint64_t now_ns(void)
{
    return rig_ns;
}

static int scripted_air(void *ctx, const struct radio_expect *e, struct dwm_frame *out)
{
    (void)ctx;
    if (e->tx_node >= RIG_MAX_NODES || e->rx_node >= RIG_MAX_NODES || !rig_air[e->tx_node][e->rx_node].present) {
        return -1;
    }
    struct rig_link *l = &rig_air[e->tx_node][e->rx_node];
    *out = l->frame;
    out->lost = (uint8_t)l->lost;
    out->taps = l->taps;
    out->payload_len = NODE_BLINK_BYTES;
    node_blink(e->tx_node, e->superframe_seq, out->payload);
    return 0;
}

void rig_link_default(uint8_t tx, uint8_t rx)
{
    struct rig_link *l = &rig_air[tx][rx];
    memset(l, 0, sizeof *l);
    l->present = 1;
    uint16_t fp_tap = (uint16_t)(740u + 3u * tx + rx);
    l->frame = (struct dwm_frame){
        .fp_index = (uint16_t)(fp_tap * 64u + 17u + tx), .fp_ampl1 = (uint16_t)(7000u + tx), .fp_ampl2 = (uint16_t)(6000u + rx),
        .fp_ampl3 = 5816, .cir_pwr = (uint16_t)(1500u + 10u * tx + rx), .rxpacc = 118, .rxpacc_nosat = 118,
        .std_noise = (uint16_t)(40u + rx), .lde_threshold = 1116, .window_start_tap = (uint16_t)(fp_tap - 5u),
        .n_taps = RIG_TAPS,
    };
    for (unsigned i = 0; i < RIG_TAPS; i++) {
        int16_t re = (int16_t)(1000 * tx + 100 * rx + (int)i), im = (int16_t)(-(int)i - 7 * tx);
        pcc_put_i16(l->taps + 4 * i, re);
        pcc_put_i16(l->taps + 4 * i + 2, im);
    }
}

void rig_init(void)
{
    memset(rig_air, 0, sizeof rig_air);
    board_host_fake_clock(&rig_ns);
    struct dwm_options o = {
        .now_ns = now_ns, .eui64 = 0x00DECA0000000042ull, .otp_vbat_3v3 = 0xA4, .otp_temp_23c = 0x80,
        .supply_mv = 3300, .temperature_cdeg = 2300, .air = scripted_air,
    };
    dwm_init(&o);
    rig_clear_out();
}

void rig_clear_out(void)
{
    rig_n_out = 0;
}

static enum pcc_verdict take(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len)
{
    (void)ctx;
    if (rig_n_out >= RIG_MAX_OUT) {
        return PCC_VERDICT_OK;
    }
    struct rig_msg *r = &rig_out[rig_n_out];
    enum pcc_verdict v = pcc_msg_decode(type, payload, len, &r->m);
    if (v != PCC_VERDICT_OK) {
        return v;
    }
    r->type = type;
    r->at_ns = rig_ns;
    if (type == PCC_CIR_REPORT_TYPE) {
        memcpy(r->taps, r->m.cir_report.taps, (size_t)r->m.cir_report.n_taps * 4u);
        r->m.cir_report.taps = r->taps;
    }
    rig_n_out++;
    return v;
}

static struct pcc_decoder out_decoder;

static void drain(struct node *n)
{
    const uint8_t *p;
    uint16_t len;
    while ((len = node_tx_peek(n, &p)) != 0) {
        pcc_decoder_feed(&out_decoder, p, len, take, NULL);
        node_tx_done(n, len);
    }
}

void rig_run_until(struct node *n, uint64_t ns, int keep_outbox)
{
    while (rig_ns < ns) {
        node_poll(n, (uint32_t)(rig_ns / 1000u));
        if (!keep_outbox) {
            drain(n);
        }
        uint64_t next = rig_ns + (uint64_t)node_idle_us(n, (uint32_t)(rig_ns / 1000u)) * 1000u;
        uint64_t ev = dwm_next_event_ns();
        if (ev && ev < next) {
            next = ev;
        }
        if (next <= rig_ns) {
            next = rig_ns + 1000u; /* the radio is busy: poll again a microsecond later */
        }
        rig_ns = next < ns ? next : ns;
    }
    node_poll(n, (uint32_t)(rig_ns / 1000u));
    if (!keep_outbox) {
        drain(n);
    }
}

void rig_send(struct node *n, uint8_t type, const union pcc_msg *m)
{
    uint8_t frame[PCC_MAX_FRAME];
    uint16_t len = pcc_msg_frame(type, m, frame);
    node_rx(n, frame, len, (uint32_t)(rig_ns / 1000u));
}

struct pcc_config rig_config(uint16_t seq)
{
    return (struct pcc_config){.seq = seq, .channel = 3, .prf_mhz = 64, .preamble_length = 128, .data_rate_kbps = 6800,
                               .preamble_code = 9, .sfd_mode = 0, .cir_taps = RIG_TAPS, .taps_before_fp = 5};
}

/* the 14 links of PROTOCOL.md 3.4, tx-rx */
static const uint8_t LINKS[14][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}, {0, 4},
                                     {0, 5}, {1, 4}, {1, 5}, {2, 4}, {2, 5}, {3, 4}, {3, 5}};

struct pcc_schedule rig_schedule(uint16_t seq, uint8_t id)
{
    struct pcc_schedule s = {.seq = seq, .superframe_period_us = 25000, .report_offset_us = 9000, .n_slots = 4};
    for (uint8_t t = 0; t < 4; t++) {
        s.slots[t].tx_node = t;
        s.slots[t].offset_us = 1000u + 2000u * t;
        for (unsigned k = 0; k < 14; k++) {
            if (LINKS[k][0] == t && LINKS[k][1] == id) {
                s.slots[t].report = 1;
            }
        }
    }
    return s;
}

void rig_start(struct node *n, uint8_t id)
{
    union pcc_msg m;
    m.config = rig_config(100);
    rig_send(n, PCC_CONFIG_TYPE, &m);
    m.schedule = rig_schedule(101, id);
    rig_send(n, PCC_SCHEDULE_TYPE, &m);
    m.start = (struct pcc_start){.seq = 102};
    rig_send(n, PCC_START_TYPE, &m);
    rig_run_until(n, rig_ns + 1000000u, 0);
}

int rig_find(uint8_t type, unsigned from)
{
    for (unsigned i = from; i < rig_n_out; i++) {
        if (rig_out[i].type == type) {
            return (int)i;
        }
    }
    return -1;
}
