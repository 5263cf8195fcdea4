/* The test rig: the node and its DW1000 (the register model) on a clock the test drives, an air
 * the test scripts, and the node's output decoded back into messages. */
#ifndef TESTS_RIG_H
#define TESTS_RIG_H

#include <stdint.h>

#include "dw1000_model.h"
#include "msg.h"
#include "node.h"

#define RIG_MAX_NODES 8u
#define RIG_TAPS 90u
#define RIG_MAX_OUT 256u

extern uint64_t rig_ns; /* the fake clock: nanoseconds */

/* What transmitter `tx` sounds like at receiver `rx` (set by the test). */
struct rig_link {
    int present; /* 0: nobody transmits: the receiver times out */
    int lost;
    struct dwm_frame frame;
    uint8_t taps[RIG_TAPS * 4u];
};
extern struct rig_link rig_air[RIG_MAX_NODES][RIG_MAX_NODES];

/* One message the node sent. */
struct rig_msg {
    uint8_t type;
    union pcc_msg m;
    uint8_t taps[PCC_MAX_TAPS * 4u]; /* a CIR_REPORT's taps, copied */
    uint64_t at_ns;                  /* when it was taken from the outbox */
};
extern struct rig_msg rig_out[RIG_MAX_OUT];
extern unsigned rig_n_out;

/* The model at power-on with the scripted air; a link per (tx, rx) with distinct registers. */
void rig_init(void);
/* Fill rig_air[tx][rx] with a frame whose registers and taps derive from (tx, rx). */
void rig_link_default(uint8_t tx, uint8_t rx);
/* Poll the node until the clock reaches `ns`, jumping from one due time to the next, and take
 * what it sends into rig_out (unless `keep_outbox`, which lets the outbox fill). */
void rig_run_until(struct node *n, uint64_t ns, int keep_outbox);
void rig_clear_out(void);
/* Send the node a message as the gateway would. */
void rig_send(struct node *n, uint8_t type, const union pcc_msg *m);
/* The project's CONFIG and the default SCHEDULE for node `id` (PROTOCOL.md 3.4, 5.3). */
struct pcc_config rig_config(uint16_t seq);
struct pcc_schedule rig_schedule(uint16_t seq, uint8_t id);
/* Bring a node to RUNNING with rig_config and rig_schedule. */
void rig_start(struct node *n, uint8_t id);
/* The index in rig_out of the first message of `type` from `from`, or -1. */
int rig_find(uint8_t type, unsigned from);

#endif
