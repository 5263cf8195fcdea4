/* The message layer: one decode and one encode for every TYPE of the dictionary, dispatched
 * through the generated PCC_MESSAGES table (Klipper's command dispatch, in miniature). */
#ifndef PCC_MSG_H
#define PCC_MSG_H

#include <stdint.h>

#include "frame.h"
#include "pcc_protocol.h"

/* Any one message, decoded. */
union pcc_msg {
#define PCC_UNION_MEMBER(NAME, name, cmd) struct pcc_##name name;
    PCC_MESSAGES(PCC_UNION_MEMBER)
#undef PCC_UNION_MEMBER
};

/* Decode a payload of `type`: the verdict the decoder counts (unknown TYPE, short, impossible). */
enum pcc_verdict pcc_msg_decode(uint8_t type, const uint8_t *payload, uint16_t len, union pcc_msg *out);

/* A whole frame for `msg` of `type` into `out` (PCC_MAX_FRAME bytes); returns its length, or 0
 * for an unknown TYPE or a message its layout cannot hold (more than PCC_MAX_SLOTS slots, a
 * CIR_REPORT over PCC_MAX_PAYLOAD). A CIR_REPORT's taps are copied from `msg->cir_report.taps`. */
uint16_t pcc_msg_frame(uint8_t type, const union pcc_msg *msg, uint8_t *out);

/* Whether `type` is a command (gateway -> node with a `seq` that its answer echoes). */
int pcc_msg_is_command(uint8_t type);

#endif
