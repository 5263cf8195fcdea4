/* The node's protocol state machine (PROTOCOL.md section 3), with no I/O of its own.
 *
 * The board feeds it the gateway's bytes (node_rx), calls node_poll as often as it can (timers
 * and the radio), and drains the bytes it queued for the gateway (node_tx_peek / node_tx_done).
 * Time is the board's microsecond counter (32 bits; every comparison is wrap-safe). */
#ifndef NODE_NODE_H
#define NODE_NODE_H

#include <stddef.h>
#include <stdint.h>

#include "frame.h"
#include "outbox.h"
#include "pcc_protocol.h"

#define NODE_FW_MAJOR 0u
#define NODE_FW_MINOR 1u
#define NODE_FW_PATCH 0u

#define NODE_HEARTBEAT_US 500000u /* STATUS every 500 ms (PROTOCOL.md 3.3, 5.9) */
/* Program a slot into the transceiver as early as this before its offset (the chip then waits for
 * DX_TIME itself): a main loop busy with a report, or a host process woken late, still programs
 * it in time. Slots are 2 ms apart (PROTOCOL.md 3.4), so a slot is programmed as soon as the one
 * before it is done. */
#define NODE_ARM_LEAD_US 4000u
/* Receive from this long before a slot's offset: the SYNCs of two nodes reach them a few hundred
 * microseconds apart (USB latency jitter, PROTOCOL.md 3.4). */
#define NODE_RX_GUARD_US 500u
/* Frame wait timeout: the guard on both sides plus a blink (about 170 us at 6.8 Mbps with 128
 * preamble symbols), so the receiver is off 800 us before the next slot's guard begins. */
#define NODE_RX_WINDOW_US 1200u
/* Reports of one superframe wait here until report_offset_us (3.4): room for node 4's four
 * 90-tap reports many times over, or one 1016-tap report (4,108 bytes framed). */
#define NODE_STAGING_BYTES 8192u
/* Room the reports leave in the outbox for ACK, NACK, INFO and STATUS. */
#define NODE_CONTROL_RESERVE_BYTES 256u
#define NODE_MAX_ANSWER_FRAME 32u

/* The blink every transmitter sends in its slot (an IEEE 802.15.4 blink, user manual 3.3 /
 * ISO/IEC 24730-62): frame control 0xC5, a sequence number, an 8-byte tag ID that here holds the
 * node id, "PCC" and the superframe number; the chip appends the 2-byte FCS. */
#define NODE_BLINK_FC 0xC5u
#define NODE_BLINK_BYTES 10u

/* The counters STATUS carries (5.9). */
struct node_counters {
    uint32_t tx_count;
    uint32_t rx_count;
    uint32_t rx_error_count;
    uint32_t overrun_count;
    uint32_t report_count;
    uint32_t sync_count;
    uint32_t late_slots;     /* slots the main loop reached too late to program (not on the wire) */
    uint32_t foreign_frames; /* good frames that were not the slot's blink (not on the wire) */
};

struct node_superframe {
    uint8_t active;
    uint8_t armed;     /* the transceiver holds slot `next` */
    uint8_t next;      /* the slot to program next */
    uint8_t n_staged;
    uint32_t seq;
    uint32_t t0_us;    /* SYNC arrival: superframe time 0 */
    uint16_t staged_bytes;
    uint16_t staged_at[PCC_MAX_SLOTS]; /* where each staged report frame starts */
};

struct node {
    uint8_t node_id;
    uint8_t role;
    uint8_t state;         /* enum pcc_node_state */
    uint8_t have_config;
    uint8_t have_schedule;
    uint8_t gateway_major; /* 0: no HELLO yet */
    uint32_t device_id;
    uint64_t eui64;
    uint32_t boot_us;
    uint32_t next_status_us;
    int16_t temperature_cdeg;
    uint16_t supply_mv;
    struct pcc_config config;
    struct pcc_schedule schedule;
    struct node_counters counters;
    struct node_superframe sf;
    uint32_t now_us; /* the time of the bytes being handled */
    /* the last answer, sent again for a retransmitted command (3.1) */
    uint8_t last_valid;
    uint8_t last_type;
    uint16_t last_seq;
    uint8_t last_len;
    uint8_t last_frame[NODE_MAX_ANSWER_FRAME];
    struct pcc_decoder decoder;
    struct outbox out;
    uint8_t staging[NODE_STAGING_BYTES];
};

/* Power-up: the chip is initialised and INFO (seq 0xFFFF) queued (3.2). */
void node_init(struct node *n, uint8_t node_id, uint8_t role, uint32_t now_us);
/* A new serial connection, or a lost one: back to IDLE, configuration gone, INFO 0xFFFF queued. */
void node_reset(struct node *n, uint32_t now_us);
/* Bytes from the gateway, read at `now_us` (a SYNC in them starts the superframe then). */
void node_rx(struct node *n, const uint8_t *data, size_t len, uint32_t now_us);
/* Timers and the radio: call it whenever anything may have happened. */
void node_poll(struct node *n, uint32_t now_us);
/* Microseconds until node_poll has timed work (0: the radio is busy, poll again soon). */
uint32_t node_idle_us(const struct node *n, uint32_t now_us);
/* The next contiguous bytes for the gateway, and how many of them were sent. */
uint16_t node_tx_peek(const struct node *n, const uint8_t **data);
void node_tx_done(struct node *n, uint16_t len);

/* The NODE_BLINK_BYTES of the blink node `tx_node` sends in its slot of superframe `seq`. */
void node_blink(uint8_t tx_node, uint32_t superframe_seq, uint8_t *out);

/* PROTOCOL.md 5.3: the field number of the first invalid CONFIG field, or -1. */
int node_config_error(const struct pcc_config *c);
/* PROTOCOL.md 5.4: whether SCHEDULE is refused with SCHEDULE_CONFLICT for node `node_id`. */
int node_schedule_conflict(const struct pcc_schedule *s, uint8_t node_id);

#endif
