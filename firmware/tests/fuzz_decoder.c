/* libFuzzer target: the frame decoder and the message layer on any bytes, under ASan and UBSan.
 *
 * The oracle is the protocol's promise, as firmware_protocol/wire/fuzz.py states it for the Python
 * decoder (PROTOCOL.md 2.3): whatever bytes come first, in whatever chunks (byte 0 of an input
 * chooses their size), the decoder never holds more than one maximal frame, and a good frame that
 * follows them (plus enough bytes to settle any frame they claimed) is decoded. And every message
 * the layer accepts survives its own encoder: decode, encode, decode gives the same message. */
#include <stdlib.h>
#include <string.h>

#include "frame.h"
#include "msg.h"

#define SENTINEL_SEQ 0xBEEFu

static int got_sentinel;
static uint8_t settle[PCC_MAX_FRAME];

static void check_round_trip(uint8_t type, const union pcc_msg *m)
{
    static uint8_t frame[PCC_MAX_FRAME];
    uint16_t n = pcc_msg_frame(type, m, frame);
    if (!n) {
        if (type == PCC_SCHEDULE_TYPE && m->schedule.n_slots > PCC_MAX_SLOTS) {
            return; /* decodable, refused by the node (SCHEDULE_CONFLICT), not encodable: as in Python */
        }
        abort(); /* a message the layer accepted that its encoder cannot write */
    }
    union pcc_msg again;
    memset(&again, 0, sizeof again);
    if (pcc_msg_decode(type, frame + PCC_HEADER_BYTES, pcc_get_u16(frame + 3), &again) != PCC_VERDICT_OK) {
        abort();
    }
    if (type == PCC_CIR_REPORT_TYPE) {
        size_t taps = (size_t)m->cir_report.n_taps * PCC_CIR_REPORT_ITEM_BYTES;
        if (memcmp(again.cir_report.taps, m->cir_report.taps, taps) != 0) {
            abort();
        }
        again.cir_report.taps = m->cir_report.taps;
    }
    if (memcmp(&again, m, sizeof again) != 0) {
        abort(); /* encode(decode(x)) decodes to something else */
    }
}

static enum pcc_verdict on_frame(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len)
{
    (void)ctx;
    union pcc_msg m;
    memset(&m, 0, sizeof m); /* padding compares equal in the round trip */
    enum pcc_verdict v = pcc_msg_decode(type, payload, len, &m);
    if (v == PCC_VERDICT_OK) {
        if (type == PCC_ACK_TYPE && m.ack.seq == SENTINEL_SEQ && m.ack.cmd_type == 0x42u) {
            got_sentinel = 1;
        }
        check_round_trip(type, &m);
    }
    return v;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static struct pcc_decoder d;
    pcc_decoder_init(&d);
    got_sentinel = 0;
    size_t chunk = size ? (size_t)(data[0] % 64u) + 1u : 1u;
    for (size_t i = 1; i < size; i += chunk) {
        pcc_decoder_feed(&d, data + i, size - i < chunk ? size - i : chunk, on_frame, NULL);
        if (d.len > PCC_MAX_FRAME) {
            abort();
        }
    }
    uint8_t sentinel[PCC_HEADER_BYTES + PCC_ACK_HEAD_BYTES + PCC_TRAILER_BYTES];
    union pcc_msg m = {.ack = {.seq = SENTINEL_SEQ, .cmd_type = 0x42u}};
    pcc_decoder_feed(&d, sentinel, pcc_msg_frame(PCC_ACK_TYPE, &m, sentinel), on_frame, NULL);
    if (!got_sentinel && d.len) {
        pcc_decoder_feed(&d, settle, sizeof settle, on_frame, NULL); /* zeros hold no SOF */
    }
    if (!got_sentinel) {
        abort(); /* lost sync: the good frame after the input was not decoded */
    }
    return 0;
}
