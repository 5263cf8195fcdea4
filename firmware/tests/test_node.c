/* The node's state machine (PROTOCOL.md section 3) over the real driver and the register model:
 * the handshake, the refusal list of 5.3 / 5.4 / 5.7, retransmissions, the superframe with its
 * reports in slot order, FINAL on the right report when frames are lost, STATUS, overruns. */
#include <string.h>

#include "check.h"
#include "rig.h"

CHECK_GLOBALS;

static struct node node;

static void boot(uint8_t id)
{
    rig_init();
    node_init(&node, id, id >= 4 ? PCC_ROLE_RECEIVER : PCC_ROLE_TRANSCEIVER, (uint32_t)(rig_ns / 1000u));
    rig_run_until(&node, rig_ns + 1000u, 0);
}

/* The answer to the last command: the last ACK / NACK sent. */
static const struct rig_msg *last_answer(void)
{
    for (unsigned i = rig_n_out; i-- > 0;) {
        if (rig_out[i].type == PCC_ACK_TYPE || rig_out[i].type == PCC_NACK_TYPE) {
            return &rig_out[i];
        }
    }
    return NULL;
}

static void command(uint8_t type, const union pcc_msg *m)
{
    rig_clear_out();
    rig_send(&node, type, m);
    rig_run_until(&node, rig_ns + 1000u, 0);
}

static void expect_nack(uint8_t type, const union pcc_msg *m, uint16_t seq, int code, uint16_t detail, const char *what)
{
    command(type, m);
    const struct rig_msg *a = last_answer();
    CHECK(a && a->type == PCC_NACK_TYPE, "%s: no NACK", what);
    if (a && a->type == PCC_NACK_TYPE) {
        CHECK(a->m.nack.seq == seq && a->m.nack.cmd_type == type && a->m.nack.code == code && a->m.nack.detail == detail,
              "%s: NACK seq %u type 0x%02X code %u detail %u, expected %u 0x%02X %d %u", what, a->m.nack.seq,
              a->m.nack.cmd_type, a->m.nack.code, a->m.nack.detail, seq, type, code, detail);
    }
}

static void expect_ack(uint8_t type, const union pcc_msg *m, uint16_t seq, const char *what)
{
    command(type, m);
    const struct rig_msg *a = last_answer();
    CHECK(a && a->type == PCC_ACK_TYPE && a->m.ack.seq == seq && a->m.ack.cmd_type == type, "%s: no ACK of seq %u", what, seq);
}

static void test_boot_and_hello(void)
{
    boot(3);
    CHECK(rig_n_out >= 2 && rig_out[0].type == PCC_INFO_TYPE, "first frame after power-up is INFO");
    const struct pcc_info *i = &rig_out[0].m.info;
    CHECK_EQ(i->seq, 0xFFFF);
    CHECK_EQ(i->node_id, 3);
    CHECK_EQ(i->device_id, PCC_DW1000_DEVICE_ID);
    CHECK_EQ(i->eui64, 0x00DECA0000000042ull);
    CHECK_EQ(i->max_taps, PCC_MAX_TAPS);
    CHECK_EQ(i->protocol_minor, PCC_PROTOCOL_MINOR);
    CHECK(rig_find(PCC_STATUS_TYPE, 0) >= 0, "STATUS right after boot");
    union pcc_msg m = {.hello = {.seq = 17, .protocol_major = 1, .protocol_minor = 0}};
    command(PCC_HELLO_TYPE, &m);
    int k = rig_find(PCC_INFO_TYPE, 0);
    CHECK(k >= 0 && rig_out[k].m.info.seq == 17, "HELLO 17 answered by INFO 17");
    CHECK_EQ(dwm_violations(), 0);
}

static void test_refusals(void)
{
    boot(1);
    union pcc_msg m;
    /* CONFIG: each invalid field gets BAD_PARAMETER with its field number (5.3) */
    struct pcc_config c;
    c = rig_config(1), c.channel = 6;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 1, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_CHANNEL, "channel 6");
    c = rig_config(2), c.prf_mhz = 32;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 2, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_PRF_MHZ, "PRF 32");
    c = rig_config(3), c.preamble_length = 100;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 3, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_PREAMBLE_LENGTH, "preamble 100");
    c = rig_config(4), c.data_rate_kbps = 1000;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 4, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_DATA_RATE_KBPS, "1000 kbps");
    c = rig_config(5), c.preamble_code = 5;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 5, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_PREAMBLE_CODE, "code 5 at 64 MHz");
    c = rig_config(6), c.prf_mhz = 16, c.preamble_code = 9;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 6, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_PREAMBLE_CODE, "code 9 at 16 MHz");
    c = rig_config(7), c.sfd_mode = 2;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 7, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_SFD_MODE, "SFD 2");
    c = rig_config(8), c.cir_taps = 0;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 8, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_CIR_TAPS, "0 taps");
    c = rig_config(9), c.cir_taps = 1017;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 9, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_CIR_TAPS, "1017 taps");
    c = rig_config(10), c.prf_mhz = 16, c.preamble_code = 3, c.cir_taps = 993;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 10, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_CIR_TAPS, "993 taps at 16 MHz");
    c = rig_config(11), c.taps_before_fp = c.cir_taps;
    m.config = c;
    expect_nack(PCC_CONFIG_TYPE, &m, 11, PCC_NACK_BAD_PARAMETER, PCC_CONFIG_FIELD_TAPS_BEFORE_FP, "taps_before_fp");

    /* SCHEDULE: every conflict of 5.4 */
    struct pcc_schedule s;
    s = rig_schedule(20, 1), s.n_slots = 0;
    m.schedule = s;
    expect_nack(PCC_SCHEDULE_TYPE, &m, 20, PCC_NACK_SCHEDULE_CONFLICT, 0, "no slots");
    s = rig_schedule(21, 1), s.superframe_period_us = 0;
    m.schedule = s;
    expect_nack(PCC_SCHEDULE_TYPE, &m, 21, PCC_NACK_SCHEDULE_CONFLICT, 0, "period 0");
    s = rig_schedule(22, 1), s.slots[2].offset_us = s.slots[1].offset_us;
    m.schedule = s;
    expect_nack(PCC_SCHEDULE_TYPE, &m, 22, PCC_NACK_SCHEDULE_CONFLICT, 0, "offsets not increasing");
    s = rig_schedule(23, 1), s.slots[3].offset_us = s.superframe_period_us;
    m.schedule = s;
    expect_nack(PCC_SCHEDULE_TYPE, &m, 23, PCC_NACK_SCHEDULE_CONFLICT, 0, "offset at the period");
    s = rig_schedule(24, 1), s.report_offset_us = s.superframe_period_us;
    m.schedule = s;
    expect_nack(PCC_SCHEDULE_TYPE, &m, 24, PCC_NACK_SCHEDULE_CONFLICT, 0, "report offset at the period");
    s = rig_schedule(25, 1), s.slots[1].report = 1;
    m.schedule = s;
    expect_nack(PCC_SCHEDULE_TYPE, &m, 25, PCC_NACK_SCHEDULE_CONFLICT, 0, "report flag on its own slot");
    /* 33 slots: built on the wire, since the struct holds 32 */
    {
        uint8_t payload[PCC_SCHEDULE_HEAD_BYTES + 33 * PCC_SLOT_BYTES], frame[PCC_MAX_FRAME];
        s = rig_schedule(26, 1);
        s.n_slots = 0;
        uint16_t n = pcc_schedule_encode_head(&s, payload);
        payload[10] = 33;
        for (unsigned i = 0; i < 33; i++) {
            struct pcc_slot sl = {.tx_node = (uint8_t)(i % 4), .report = 0, .offset_us = 100u * (i + 1u)};
            n = (uint16_t)(n + pcc_slot_encode_head(&sl, payload + n));
        }
        rig_clear_out();
        uint16_t len = pcc_frame(frame, PCC_SCHEDULE_TYPE, payload, n);
        node_rx(&node, frame, len, (uint32_t)(rig_ns / 1000u));
        rig_run_until(&node, rig_ns + 1000u, 0);
        const struct rig_msg *a = last_answer();
        CHECK(a && a->type == PCC_NACK_TYPE && a->m.nack.code == PCC_NACK_SCHEDULE_CONFLICT, "33 slots refused");
    }
    m.start = (struct pcc_start){.seq = 30};
    expect_nack(PCC_START_TYPE, &m, 30, PCC_NACK_NOT_CONFIGURED, 0, "START before CONFIG and SCHEDULE");
    m.stop = (struct pcc_stop){.seq = 31};
    expect_ack(PCC_STOP_TYPE, &m, 31, "STOP when not running");
    CHECK_EQ(node.state, PCC_STATE_IDLE);

    /* BAD_LENGTH: a short command, its seq from the first two bytes, or 0xFFFF with fewer */
    {
        uint8_t payload[4] = {0x34, 0x12, 3, 64}, frame[32];
        rig_clear_out();
        uint16_t len = pcc_frame(frame, PCC_CONFIG_TYPE, payload, 4);
        node_rx(&node, frame, len, (uint32_t)(rig_ns / 1000u));
        rig_run_until(&node, rig_ns + 1000u, 0);
        const struct rig_msg *a = last_answer();
        CHECK(a && a->type == PCC_NACK_TYPE && a->m.nack.code == PCC_NACK_BAD_LENGTH && a->m.nack.seq == 0x1234 &&
                  a->m.nack.cmd_type == PCC_CONFIG_TYPE, "short CONFIG: NACK BAD_LENGTH seq 0x1234");
        rig_clear_out();
        len = pcc_frame(frame, PCC_START_TYPE, payload, 1);
        node_rx(&node, frame, len, (uint32_t)(rig_ns / 1000u));
        rig_run_until(&node, rig_ns + 1000u, 0);
        a = last_answer();
        CHECK(a && a->type == PCC_NACK_TYPE && a->m.nack.code == PCC_NACK_BAD_LENGTH && a->m.nack.seq == 0xFFFF,
              "1-byte START: NACK BAD_LENGTH seq 0xFFFF");
        /* a short SYNC is only counted */
        rig_clear_out();
        len = pcc_frame(frame, PCC_SYNC_TYPE, payload, 4);
        node_rx(&node, frame, len, (uint32_t)(rig_ns / 1000u));
        rig_run_until(&node, rig_ns + 1000u, 0);
        CHECK(last_answer() == NULL, "short SYNC answered");
        /* UNKNOWN_COMMAND: a good frame of a TYPE the dictionary lacks */
        rig_clear_out();
        len = pcc_frame(frame, 0x07, payload, 2);
        node_rx(&node, frame, len, (uint32_t)(rig_ns / 1000u));
        rig_run_until(&node, rig_ns + 1000u, 0);
        a = last_answer();
        CHECK(a && a->type == PCC_NACK_TYPE && a->m.nack.code == PCC_NACK_UNKNOWN_COMMAND && a->m.nack.cmd_type == 0x07 &&
                  a->m.nack.seq == 0x1234, "TYPE 0x07: NACK UNKNOWN_COMMAND");
    }

    /* configured, running: CONFIG and SCHEDULE are BUSY, START and STOP idempotent */
    m.config = rig_config(40);
    expect_ack(PCC_CONFIG_TYPE, &m, 40, "CONFIG");
    CHECK_EQ(node.state, PCC_STATE_IDLE);
    m.schedule = rig_schedule(41, 1);
    expect_ack(PCC_SCHEDULE_TYPE, &m, 41, "SCHEDULE");
    CHECK_EQ(node.state, PCC_STATE_CONFIGURED);
    m.start = (struct pcc_start){.seq = 42};
    expect_ack(PCC_START_TYPE, &m, 42, "START");
    m.start = (struct pcc_start){.seq = 43};
    expect_ack(PCC_START_TYPE, &m, 43, "START when running");
    CHECK_EQ(node.state, PCC_STATE_RUNNING);
    m.config = rig_config(44);
    expect_nack(PCC_CONFIG_TYPE, &m, 44, PCC_NACK_BUSY, 0, "CONFIG while running");
    m.schedule = rig_schedule(45, 1);
    expect_nack(PCC_SCHEDULE_TYPE, &m, 45, PCC_NACK_BUSY, 0, "SCHEDULE while running");
    m.stop = (struct pcc_stop){.seq = 46};
    expect_ack(PCC_STOP_TYPE, &m, 46, "STOP");
    CHECK_EQ(node.state, PCC_STATE_CONFIGURED);

    /* a retransmission is answered again and applied once */
    m.config = rig_config(47);
    expect_ack(PCC_CONFIG_TYPE, &m, 47, "CONFIG 47");
    uint32_t before = dwm_counters()->transactions;
    expect_ack(PCC_CONFIG_TYPE, &m, 47, "CONFIG 47 again");
    CHECK(dwm_counters()->transactions - before < 4, "a retransmitted CONFIG programmed the chip again (%u transactions)",
          dwm_counters()->transactions - before);

    /* another protocol major: every command but HELLO is refused */
    m.hello = (struct pcc_hello){.seq = 50, .protocol_major = 2, .protocol_minor = 0};
    command(PCC_HELLO_TYPE, &m);
    CHECK(rig_find(PCC_INFO_TYPE, 0) >= 0, "HELLO 2.0 answered by INFO");
    m.start = (struct pcc_start){.seq = 51};
    expect_nack(PCC_START_TYPE, &m, 51, PCC_NACK_VERSION_MISMATCH, 0, "START after HELLO 2.0");
    CHECK_EQ(dwm_violations(), 0);
}

static void sync_at(uint32_t seq)
{
    union pcc_msg m = {.sync = {.superframe_seq = seq, .gateway_time_us = 1700000000000000ull}};
    rig_send(&node, PCC_SYNC_TYPE, &m);
}

/* Run one superframe on node 4 (it reports the slots of transmitters 0-3) and return how many
 * CIR_REPORTs came, checking order, contents and that FINAL is on the last one only. */
static unsigned superframe(uint32_t seq, const int lost[4])
{
    for (uint8_t t = 0; t < 4; t++) {
        rig_air[t][4].lost = lost[t];
    }
    rig_clear_out();
    uint64_t t0 = rig_ns;
    sync_at(seq);
    rig_run_until(&node, t0 + 25000000u, 0);
    unsigned n = 0;
    int last_tx = -1;
    for (unsigned i = 0; i < rig_n_out; i++) {
        if (rig_out[i].type != PCC_CIR_REPORT_TYPE) {
            continue;
        }
        const struct pcc_cir_report *r = &rig_out[i].m.cir_report;
        const struct rig_link *l = &rig_air[r->tx_id][4];
        CHECK(r->superframe_seq == seq && r->rx_id == 4, "report of superframe %u from node %u", r->superframe_seq, r->rx_id);
        CHECK((int)r->tx_id > last_tx, "reports out of slot order: %u after %d", r->tx_id, last_tx);
        CHECK(!lost[r->tx_id], "a report for the lost frame of node %u", r->tx_id);
        last_tx = r->tx_id;
        CHECK_EQ(r->fp_index, l->frame.fp_index);
        CHECK_EQ(r->fp_ampl1, l->frame.fp_ampl1);
        CHECK_EQ(r->fp_ampl2, l->frame.fp_ampl2);
        CHECK_EQ(r->cir_pwr, l->frame.cir_pwr);
        CHECK_EQ(r->std_noise, l->frame.std_noise);
        CHECK_EQ(r->lde_threshold, l->frame.lde_threshold);
        CHECK_EQ(r->window_start_tap, l->frame.window_start_tap);
        CHECK_EQ(r->n_taps, RIG_TAPS);
        CHECK(memcmp(r->taps, l->taps, RIG_TAPS * 4u) == 0, "taps of link %u-4 differ from the accumulator's", r->tx_id);
        CHECK(rig_out[i].at_ns >= t0 + 9000000u, "report sent %llu us after SYNC, before report_offset_us",
              (unsigned long long)((rig_out[i].at_ns - t0) / 1000u));
        n++;
    }
    /* FINAL: on the last report sent and on no other */
    int final_at = -1, last_at = -1;
    for (unsigned i = 0; i < rig_n_out; i++) {
        if (rig_out[i].type == PCC_CIR_REPORT_TYPE) {
            last_at = (int)i;
            if (rig_out[i].m.cir_report.flags & PCC_CIR_FINAL) {
                CHECK(final_at < 0, "two FINAL reports in superframe %u", seq);
                final_at = (int)i;
            }
        }
    }
    CHECK(final_at == last_at, "FINAL on report %d, the last report is %d (superframe %u)", final_at, last_at, seq);
    return n;
}

static void test_superframes_and_final(void)
{
    boot(4);
    for (uint8_t t = 0; t < 4; t++) {
        rig_link_default(t, 4);
    }
    rig_start(&node, 4);
    CHECK_EQ(node.state, PCC_STATE_RUNNING);
    const int none[4] = {0, 0, 0, 0}, last[4] = {0, 0, 0, 1}, middle[4] = {0, 1, 0, 0}, two[4] = {0, 1, 0, 1},
              all[4] = {1, 1, 1, 1}, first[4] = {1, 0, 0, 0};
    CHECK_EQ(superframe(1, none), 4);
    CHECK_EQ(superframe(2, last), 3); /* FINAL moves to node 2's report */
    CHECK_EQ(superframe(3, middle), 3);
    CHECK_EQ(superframe(4, two), 2);
    CHECK_EQ(superframe(5, first), 3);
    CHECK_EQ(superframe(6, all), 0); /* nothing received: no report, no FINAL */
    CHECK_EQ(superframe(7, none), 4);
    CHECK_EQ(node.counters.sync_count, 7);
    CHECK_EQ(node.counters.rx_count, 4 + 3 + 3 + 2 + 3 + 0 + 4);
    CHECK_EQ(node.counters.rx_error_count, 0 + 1 + 1 + 2 + 1 + 4 + 0);
    CHECK_EQ(node.counters.report_count, 19);
    CHECK_EQ(node.counters.late_slots, 0);
    CHECK_EQ(dwm_violations(), 0);
    if (dwm_violations()) {
        fprintf(stderr, "model: %s\n", dwm_first_violation());
    }

    /* node 1 transmits in slot 1 and reports only link 0-1 */
    boot(1);
    rig_link_default(0, 1);
    rig_link_default(2, 1);
    rig_link_default(3, 1);
    rig_start(&node, 1);
    uint32_t tx0 = dwm_counters()->tx_frames;
    rig_clear_out();
    uint64_t t0 = rig_ns;
    sync_at(9);
    rig_run_until(&node, t0 + 25000000u, 0);
    int k = rig_find(PCC_CIR_REPORT_TYPE, 0);
    CHECK(k >= 0 && rig_out[k].m.cir_report.tx_id == 0 && (rig_out[k].m.cir_report.flags & PCC_CIR_FINAL),
          "node 1 reports link 0-1 with FINAL");
    CHECK(rig_find(PCC_CIR_REPORT_TYPE, (unsigned)k + 1u) < 0, "node 1 reported more than link 0-1");
    CHECK_EQ(dwm_counters()->tx_frames - tx0, 1);
    CHECK_EQ(node.counters.tx_count, 1);

    /* SYNC outside RUNNING is ignored */
    union pcc_msg m = {.stop = {.seq = 200}};
    rig_send(&node, PCC_STOP_TYPE, &m);
    uint32_t syncs = node.counters.sync_count;
    sync_at(10);
    rig_run_until(&node, rig_ns + 25000000u, 0);
    CHECK_EQ(node.counters.sync_count, syncs);
    CHECK_EQ(dwm_violations(), 0);
}

static void test_status_and_overrun(void)
{
    boot(5);
    for (uint8_t t = 0; t < 4; t++) {
        rig_link_default(t, 5);
    }
    rig_start(&node, 5);
    rig_clear_out();
    uint64_t t0 = rig_ns;
    rig_run_until(&node, t0 + 2000000000ull, 0);
    unsigned statuses = 0;
    for (unsigned i = 0; i < rig_n_out; i++) {
        if (rig_out[i].type == PCC_STATUS_TYPE) {
            statuses++;
            CHECK_EQ(rig_out[i].m.status.state, PCC_STATE_RUNNING);
            CHECK(rig_out[i].m.status.temperature_cdeg > 2000 && rig_out[i].m.status.temperature_cdeg < 2600,
                  "SAR temperature %d cdeg", rig_out[i].m.status.temperature_cdeg);
            CHECK(rig_out[i].m.status.supply_mv > 3200 && rig_out[i].m.status.supply_mv < 3400, "SAR supply %u mV",
                  rig_out[i].m.status.supply_mv);
        }
    }
    CHECK(statuses == 4, "%u STATUS in 2 s, 4 expected (every 500 ms)", statuses);
    /* nobody drains the serial line: the reports overflow the outbox and are counted, not queued */
    uint32_t overrun = node.counters.overrun_count;
    for (uint32_t sf = 0; sf < 12; sf++) {
        sync_at(100 + sf);
        rig_run_until(&node, rig_ns + 25000000u, 1);
    }
    CHECK(node.counters.overrun_count > overrun, "no overrun with a full outbox");
    CHECK(outbox_free(&node.out) >= NODE_CONTROL_RESERVE_BYTES - 64u, "reports took the room kept for answers");
    CHECK_EQ(dwm_violations(), 0);
}

int main(void)
{
    test_boot_and_hello();
    test_refusals();
    test_superframes_and_final();
    test_status_and_overrun();
    return CHECK_DONE("test_node");
}
