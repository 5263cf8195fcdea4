/* The node's state machine: PROTOCOL.md section 3, command by command, slot by slot.
 *
 * Commands arrive through the frame decoder (proto/frame.c) and the generated message layouts
 * (proto/pcc_protocol.h); the superframe runs from node_poll: each slot is programmed into the
 * transceiver NODE_ARM_LEAD_US before its offset (delayed TX or RX: the chip keeps the time), a
 * received frame's diagnostics and accumulator window go straight into a report frame in the
 * staging buffer, and from report_offset_us on the reports move to the outbox in slot order,
 * FINAL on the last one that goes out (3.4). */
#include "node.h"

#include <string.h>

#include "msg.h"
#include "radio.h"

/* Wrap-safe: whether a is at or after b on the 32-bit microsecond clock. */
static int reached(uint32_t now, uint32_t at)
{
    return (int32_t)(now - at) >= 0;
}

/* -- validation (PROTOCOL.md 5.3, 5.4) ------------------------------------------------------ */

static int one_of(uint32_t v, const uint16_t *allowed, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        if (v == allowed[i]) {
            return 1;
        }
    }
    return 0;
}

#define COUNT(a) (sizeof(a) / sizeof((a)[0]))

/* Accumulator lengths, user manual 7.2.38 (register 0x25): 992 taps at 16 MHz PRF, 1016 at 64 */
#define ACC_TAPS_16MHZ 992u
#define ACC_TAPS_64MHZ 1016u

int node_config_error(const struct pcc_config *c)
{
    static const uint16_t channels[] = {1, 2, 3, 4, 5, 7};
    static const uint16_t prfs[] = {16, 64};
    static const uint16_t preambles[] = {64, 128, 256, 512, 1024, 1536, 2048, 4096};
    static const uint16_t rates[] = {110, 850, 6800};
    static const uint16_t sfds[] = {0, 1};
    if (!one_of(c->channel, channels, COUNT(channels))) {
        return PCC_CONFIG_FIELD_CHANNEL;
    }
    if (!one_of(c->prf_mhz, prfs, COUNT(prfs))) {
        return PCC_CONFIG_FIELD_PRF_MHZ;
    }
    if (!one_of(c->preamble_length, preambles, COUNT(preambles))) {
        return PCC_CONFIG_FIELD_PREAMBLE_LENGTH;
    }
    if (!one_of(c->data_rate_kbps, rates, COUNT(rates))) {
        return PCC_CONFIG_FIELD_DATA_RATE_KBPS;
    }
    if (!one_of(c->sfd_mode, sfds, COUNT(sfds))) {
        return PCC_CONFIG_FIELD_SFD_MODE;
    }
    unsigned lo = c->prf_mhz == 16 ? 1u : 9u, hi = c->prf_mhz == 16 ? 8u : 24u;
    if (c->preamble_code < lo || c->preamble_code > hi) {
        return PCC_CONFIG_FIELD_PREAMBLE_CODE;
    }
    unsigned acc = c->prf_mhz == 16 ? ACC_TAPS_16MHZ : ACC_TAPS_64MHZ;
    if (c->cir_taps < 1 || c->cir_taps > acc) {
        return PCC_CONFIG_FIELD_CIR_TAPS;
    }
    if (c->taps_before_fp >= c->cir_taps) {
        return PCC_CONFIG_FIELD_TAPS_BEFORE_FP;
    }
    return -1;
}

int node_schedule_conflict(const struct pcc_schedule *s, uint8_t node_id)
{
    if (s->n_slots < 1 || s->n_slots > PCC_MAX_SLOTS || s->superframe_period_us == 0) {
        return 1;
    }
    for (unsigned i = 1; i < s->n_slots; i++) {
        if (s->slots[i].offset_us <= s->slots[i - 1].offset_us) {
            return 1;
        }
    }
    if (s->slots[s->n_slots - 1].offset_us >= s->superframe_period_us || s->report_offset_us >= s->superframe_period_us) {
        return 1;
    }
    for (unsigned i = 0; i < s->n_slots; i++) {
        if (s->slots[i].report && s->slots[i].tx_node == node_id) {
            return 1;
        }
    }
    return 0;
}

/* -- output ------------------------------------------------------------------------------- */

static void send_frame(struct node *n, const uint8_t *frame, uint16_t len)
{
    (void)outbox_put(&n->out, frame, len); /* control frames have NODE_CONTROL_RESERVE_BYTES kept free */
}

static void send_msg(struct node *n, uint8_t type, const union pcc_msg *msg)
{
    uint8_t frame[PCC_HEADER_BYTES + PCC_INFO_HEAD_BYTES + PCC_STATUS_HEAD_BYTES + PCC_TRAILER_BYTES];
    uint16_t len = pcc_msg_frame(type, msg, frame);
    send_frame(n, frame, len);
}

static void send_info(struct node *n, uint16_t seq)
{
    union pcc_msg m;
    m.info = (struct pcc_info){
        .seq = seq, .protocol_major = PCC_PROTOCOL_MAJOR, .protocol_minor = PCC_PROTOCOL_MINOR,
        .node_id = n->node_id, .role = n->role, .fw_major = NODE_FW_MAJOR, .fw_minor = NODE_FW_MINOR,
        .fw_patch = NODE_FW_PATCH, .device_id = n->device_id, .max_taps = PCC_MAX_TAPS, .eui64 = n->eui64,
    };
    send_msg(n, PCC_INFO_TYPE, &m);
}

static void send_status(struct node *n, uint32_t now_us)
{
    if (!n->sf.active) { /* the SAR reading programs RF registers: never during a slot */
        radio_sensors(&n->temperature_cdeg, &n->supply_mv);
    }
    const struct node_counters *c = &n->counters;
    union pcc_msg m;
    m.status = (struct pcc_status){
        .uptime_ms = (uint32_t)((uint32_t)(now_us - n->boot_us) / 1000u), .state = n->state,
        .tx_count = c->tx_count, .rx_count = c->rx_count, .rx_error_count = c->rx_error_count,
        .overrun_count = c->overrun_count, .report_count = c->report_count, .sync_count = c->sync_count,
        .temperature_cdeg = n->temperature_cdeg, .supply_mv = n->supply_mv,
    };
    send_msg(n, PCC_STATUS_TYPE, &m);
}

/* ACK or NACK a command, remembering the answer for a retransmission of it (3.1). */
static void answer(struct node *n, uint16_t seq, uint8_t cmd_type, int nack_code, uint16_t detail)
{
    union pcc_msg m;
    uint8_t type;
    if (nack_code) {
        m.nack = (struct pcc_nack){.seq = seq, .cmd_type = cmd_type, .code = (uint8_t)nack_code, .detail = detail};
        type = PCC_NACK_TYPE;
    } else {
        m.ack = (struct pcc_ack){.seq = seq, .cmd_type = cmd_type};
        type = PCC_ACK_TYPE;
    }
    n->last_len = (uint8_t)pcc_msg_frame(type, &m, n->last_frame);
    n->last_seq = seq;
    n->last_type = cmd_type;
    n->last_valid = 1;
    send_frame(n, n->last_frame, n->last_len);
}

/* -- the superframe ------------------------------------------------------------------------ */

/* Move the staged reports to the outbox in slot order; FINAL on the last one that fits. */
static void commit_reports(struct node *n)
{
    struct node_superframe *sf = &n->sf;
    uint16_t room = outbox_free(&n->out);
    room = room > NODE_CONTROL_RESERVE_BYTES ? (uint16_t)(room - NODE_CONTROL_RESERVE_BYTES) : 0u;
    unsigned fit = 0;
    uint32_t total = 0;
    for (unsigned i = 0; i < sf->n_staged; i++) {
        uint8_t *f = n->staging + sf->staged_at[i];
        uint32_t len = PCC_HEADER_BYTES + pcc_get_u16(f + 3) + PCC_TRAILER_BYTES;
        if (total + len > room) {
            break;
        }
        total += len;
        fit = i + 1;
    }
    for (unsigned i = 0; i < fit; i++) {
        uint8_t *f = n->staging + sf->staged_at[i];
        if (i + 1 == fit) {
            f[PCC_HEADER_BYTES + 31] |= PCC_CIR_FINAL; /* flags, PROTOCOL.md 5.8 offset 31 */
        }
        uint16_t len = pcc_frame_seal(f);
        (void)outbox_put(&n->out, f, len);
        n->counters.report_count++;
    }
    n->counters.overrun_count += sf->n_staged - fit;
    sf->n_staged = 0;
    sf->staged_bytes = 0;
}

static void stage_report(struct node *n, const struct pcc_slot *slot)
{
    struct node_superframe *sf = &n->sf;
    uint16_t taps = n->config.cir_taps;
    uint32_t payload = PCC_CIR_REPORT_HEAD_BYTES + (uint32_t)taps * PCC_CIR_REPORT_ITEM_BYTES;
    uint32_t len = PCC_HEADER_BYTES + payload + PCC_TRAILER_BYTES;
    if (sf->staged_bytes + len > NODE_STAGING_BYTES) {
        n->counters.overrun_count++;
        return;
    }
    uint8_t *f = n->staging + sf->staged_bytes;
    struct radio_diag d;
    /* the window goes straight behind the 40-byte header (PROTOCOL.md 2.3, "Why not COBS") */
    radio_read_report(&d, taps, n->config.taps_before_fp, f + PCC_HEADER_BYTES + PCC_CIR_REPORT_HEAD_BYTES);
    struct pcc_cir_report r = {
        .superframe_seq = sf->seq, .tx_id = slot->tx_node, .rx_id = n->node_id, .rx_timestamp = d.rx_timestamp,
        .fp_index = d.fp_index, .fp_ampl1 = d.fp_ampl1, .fp_ampl2 = d.fp_ampl2, .fp_ampl3 = d.fp_ampl3,
        .cir_pwr = d.cir_pwr, .rxpacc = d.rxpacc, .rxpacc_nosat = d.rxpacc_nosat, .std_noise = d.std_noise,
        .lde_threshold = d.lde_threshold, .window_start_tap = d.window_start_tap, .flags = d.flags, .n_taps = taps,
    };
    pcc_cir_report_encode_head(&r, f + PCC_HEADER_BYTES);
    pcc_frame_head(f, PCC_CIR_REPORT_TYPE, (uint16_t)payload);
    sf->staged_at[sf->n_staged++] = sf->staged_bytes;
    sf->staged_bytes = (uint16_t)(sf->staged_bytes + len);
}

void node_blink(uint8_t tx_node, uint32_t superframe_seq, uint8_t *b)
{
    b[0] = NODE_BLINK_FC;
    b[1] = (uint8_t)superframe_seq;
    b[2] = tx_node;
    b[3] = 'P';
    b[4] = 'C';
    b[5] = 'C';
    pcc_put_u32(b + 6, superframe_seq);
}

/* A good frame in a slot: the slot transmitter's blink of this superframe, or someone else's. */
static int is_slot_blink(const struct node *n, const struct pcc_slot *slot)
{
    uint8_t got[NODE_BLINK_BYTES + 2];
    uint8_t want[NODE_BLINK_BYTES];
    node_blink(slot->tx_node, n->sf.seq, want);
    return radio_read_frame(got, sizeof got) == NODE_BLINK_BYTES && memcmp(got, want, NODE_BLINK_BYTES) == 0;
}

static int own_slot(const struct node *n, const struct pcc_slot *slot)
{
    return slot->tx_node == n->node_id;
}

static void slot_done(struct node *n, const struct pcc_slot *slot, enum radio_event ev)
{
    struct node_counters *c = &n->counters;
    if (own_slot(n, slot)) {
        if (ev == RADIO_TX_DONE) {
            c->tx_count++;
        }
        return;
    }
    if (ev != RADIO_RX_GOOD) {
        c->rx_error_count++;
        return;
    }
    c->rx_count++;
    if (!is_slot_blink(n, slot)) {
        c->foreign_frames++;
        return;
    }
    if (slot->report) {
        stage_report(n, slot);
    }
}

static enum radio_event arm_slot(struct node *n, const struct pcc_slot *slot)
{
    if (own_slot(n, slot)) {
        uint8_t blink[NODE_BLINK_BYTES];
        node_blink(n->node_id, n->sf.seq, blink);
        return radio_transmit_at(slot->offset_us, blink, NODE_BLINK_BYTES);
    }
    struct radio_expect e = {.tx_node = slot->tx_node, .rx_node = n->node_id, .superframe_seq = n->sf.seq};
    uint32_t guard = slot->offset_us < NODE_RX_GUARD_US ? slot->offset_us : NODE_RX_GUARD_US;
    return radio_listen_at(slot->offset_us - guard, NODE_RX_WINDOW_US, &e);
}

static void superframe_end(struct node *n, int send)
{
    if (n->sf.armed) {
        radio_off();
    }
    if (send) {
        commit_reports(n);
    }
    n->sf.active = 0;
    n->sf.armed = 0;
    n->sf.n_staged = 0;
    n->sf.staged_bytes = 0;
}

static void superframe_start(struct node *n, uint32_t seq)
{
    if (n->sf.active) { /* the last one overran: what it has is sent now, not held back (3.4) */
        superframe_end(n, 1);
    }
    n->counters.sync_count++;
    n->sf.active = 1;
    n->sf.armed = 0;
    n->sf.next = 0;
    n->sf.seq = seq;
    n->sf.t0_us = n->now_us;
    radio_mark_superframe();
}

static void superframe_step(struct node *n, uint32_t now_us)
{
    struct node_superframe *sf = &n->sf;
    const struct pcc_schedule *s = &n->schedule;
    while (sf->active) {
        if (sf->armed) {
            enum radio_event ev = radio_poll();
            if (ev == RADIO_BUSY) {
                return;
            }
            if (ev == RADIO_LATE) {
                n->counters.late_slots++;
            }
            slot_done(n, &s->slots[sf->next], ev);
            sf->armed = 0;
            sf->next++;
            continue;
        }
        if (sf->next < s->n_slots) {
            const struct pcc_slot *slot = &s->slots[sf->next];
            uint32_t arm_at = sf->t0_us + slot->offset_us - NODE_ARM_LEAD_US;
            if (!reached(now_us, arm_at)) {
                return;
            }
            if (own_slot(n, slot) && n->role == PCC_ROLE_RECEIVER) {
                sf->next++; /* a receiver-only node never transmits */
                continue;
            }
            enum radio_event ev = arm_slot(n, slot);
            if (ev == RADIO_LATE) {
                n->counters.late_slots++;
                slot_done(n, slot, ev);
                sf->next++;
                continue;
            }
            sf->armed = 1;
            continue;
        }
        if (!reached(now_us, sf->t0_us + s->report_offset_us)) {
            return;
        }
        superframe_end(n, 1);
    }
}

/* -- commands ------------------------------------------------------------------------------ */

static void on_command(struct node *n, uint8_t type, const union pcc_msg *m, uint16_t seq)
{
    switch (type) {
    case PCC_CONFIG_TYPE: {
        int bad = node_config_error(&m->config);
        if (n->state == PCC_STATE_RUNNING) {
            answer(n, seq, type, PCC_NACK_BUSY, 0);
        } else if (bad >= 0) {
            answer(n, seq, type, PCC_NACK_BAD_PARAMETER, (uint16_t)bad);
        } else {
            n->config = m->config;
            n->have_config = 1;
            radio_configure(&n->config);
            answer(n, seq, type, 0, 0);
        }
        break;
    }
    case PCC_SCHEDULE_TYPE:
        if (n->state == PCC_STATE_RUNNING) {
            answer(n, seq, type, PCC_NACK_BUSY, 0);
        } else if (node_schedule_conflict(&m->schedule, n->node_id)) {
            answer(n, seq, type, PCC_NACK_SCHEDULE_CONFLICT, 0);
        } else {
            n->schedule = m->schedule;
            n->have_schedule = 1;
            answer(n, seq, type, 0, 0);
        }
        break;
    case PCC_START_TYPE:
        if (!n->have_config || !n->have_schedule) {
            answer(n, seq, type, PCC_NACK_NOT_CONFIGURED, 0);
        } else {
            n->state = PCC_STATE_RUNNING;
            answer(n, seq, type, 0, 0);
        }
        break;
    case PCC_STOP_TYPE:
        if (n->state == PCC_STATE_RUNNING) {
            superframe_end(n, 0);
            n->state = PCC_STATE_CONFIGURED;
        }
        answer(n, seq, type, 0, 0);
        break;
    default: /* a command of this dictionary the node has no handler for */
        answer(n, seq, type, PCC_NACK_UNKNOWN_COMMAND, 0);
        break;
    }
    if (n->state == PCC_STATE_IDLE && n->have_config && n->have_schedule) {
        n->state = PCC_STATE_CONFIGURED;
    }
}

/* NACK a frame that could not become a command; its seq is in its first two bytes (5.7). */
static void refuse(struct node *n, uint8_t type, const uint8_t *payload, uint16_t len, int code)
{
    answer(n, len >= 2 ? pcc_get_u16(payload) : PCC_SEQ_AFTER_RESET, type, code, 0);
}

static enum pcc_verdict on_frame(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len)
{
    struct node *n = ctx;
    union pcc_msg m;
    enum pcc_verdict v = pcc_msg_decode(type, payload, len, &m);
    if (v == PCC_VERDICT_UNKNOWN_TYPE) {
        refuse(n, type, payload, len, PCC_NACK_UNKNOWN_COMMAND);
        return v;
    }
    if (v == PCC_VERDICT_SHORT) {
        if (pcc_msg_is_command(type)) { /* a short SYNC is only counted, as a lost one */
            refuse(n, type, payload, len, PCC_NACK_BAD_LENGTH);
        }
        return v;
    }
    if (v != PCC_VERDICT_OK) {
        return v;
    }
    if (type == PCC_SYNC_TYPE) {
        if (n->state == PCC_STATE_RUNNING) { /* otherwise ignored (3.3) */
            superframe_start(n, m.sync.superframe_seq);
        }
        return v;
    }
    if (!pcc_msg_is_command(type)) {
        return v; /* node -> gateway messages echoed back: nothing to do */
    }
    if (type == PCC_HELLO_TYPE) { /* answered by INFO, always, in every state (3.2) */
        n->gateway_major = m.hello.protocol_major;
        send_info(n, m.hello.seq);
        return v;
    }
    uint16_t seq = pcc_get_u16(payload); /* every command begins with its seq (3.1) */
    if (n->last_valid && n->last_seq == seq && n->last_type == type) {
        send_frame(n, n->last_frame, n->last_len); /* a retransmission: answer again, apply once */
        return v;
    }
    if (n->gateway_major && n->gateway_major != PCC_PROTOCOL_MAJOR) {
        answer(n, seq, type, PCC_NACK_VERSION_MISMATCH, 0);
        return v;
    }
    on_command(n, type, &m, seq);
    return v;
}

/* -- the board's interface ------------------------------------------------------------------- */

void node_reset(struct node *n, uint32_t now_us)
{
    if (n->sf.active) {
        superframe_end(n, 0);
    }
    n->state = PCC_STATE_IDLE;
    n->have_config = 0;
    n->have_schedule = 0;
    n->gateway_major = 0;
    n->last_valid = 0;
    memset(&n->sf, 0, sizeof n->sf);
    pcc_decoder_init(&n->decoder);
    outbox_init(&n->out);
    n->now_us = now_us;
    n->next_status_us = now_us;
    send_info(n, PCC_SEQ_AFTER_RESET);
}

void node_init(struct node *n, uint8_t node_id, uint8_t role, uint32_t now_us)
{
    memset(n, 0, sizeof *n);
    n->node_id = node_id;
    n->role = role;
    n->boot_us = now_us;
    (void)radio_init(&n->device_id, &n->eui64); /* a wrong id is reported in INFO: the gateway refuses it */
    node_reset(n, now_us);
}

void node_rx(struct node *n, const uint8_t *data, size_t len, uint32_t now_us)
{
    n->now_us = now_us;
    pcc_decoder_feed(&n->decoder, data, len, on_frame, n);
}

void node_poll(struct node *n, uint32_t now_us)
{
    n->now_us = now_us;
    superframe_step(n, now_us);
    if (reached(now_us, n->next_status_us)) {
        send_status(n, now_us);
        n->next_status_us += NODE_HEARTBEAT_US;
        if (reached(now_us, n->next_status_us)) { /* fell behind: no burst of heartbeats */
            n->next_status_us = now_us + NODE_HEARTBEAT_US;
        }
    }
}

uint32_t node_idle_us(const struct node *n, uint32_t now_us)
{
    uint32_t idle = reached(now_us, n->next_status_us) ? 0u : n->next_status_us - now_us;
    const struct node_superframe *sf = &n->sf;
    if (sf->active && !sf->armed) {
        uint32_t at = sf->next < n->schedule.n_slots
                          ? sf->t0_us + n->schedule.slots[sf->next].offset_us - NODE_ARM_LEAD_US
                          : sf->t0_us + n->schedule.report_offset_us;
        uint32_t until = reached(now_us, at) ? 0u : at - now_us;
        idle = until < idle ? until : idle;
    }
    return idle;
}

uint16_t node_tx_peek(const struct node *n, const uint8_t **data)
{
    return outbox_peek(&n->out, data);
}

void node_tx_done(struct node *n, uint16_t len)
{
    outbox_consume(&n->out, len);
}
