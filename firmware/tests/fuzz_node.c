/* libFuzzer target: any bytes on the node's serial input, through the frame decoder into the node
 * (and from it the driver and the register model), under AddressSanitizer and UBSan.
 *
 * The oracle is the protocol's promise (PROTOCOL.md 2.3, as firmware_protocol/wire/fuzz.py states
 * it for the Python decoder): whatever came first, the decoder never holds more than one maximal
 * frame, a good HELLO that follows (plus enough bytes to settle any frame the input claimed) is
 * answered by its INFO; and the node only ever sends good frames, and the model sees no
 * transaction the user manual forbids. A failure aborts, which libFuzzer reports as a crash. */
#include <stdlib.h>
#include <string.h>

#include "rig.h"

#define SENTINEL_SEQ 0xBEEFu
#define CHUNK_STEP_US 200u
#define SETTLE_AFTER_US 30000u /* a superframe the input started is over by then */

static struct node node;
static struct pcc_decoder out_dec;
static int got_sentinel;
static uint8_t settle[PCC_MAX_FRAME];

static enum pcc_verdict on_output(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len)
{
    (void)ctx;
    union pcc_msg m;
    enum pcc_verdict v = pcc_msg_decode(type, payload, len, &m);
    if (v == PCC_VERDICT_OK && type == PCC_INFO_TYPE && m.info.seq == SENTINEL_SEQ) {
        got_sentinel = 1;
    }
    return v;
}

static void drain(void)
{
    const uint8_t *p;
    uint16_t n;
    while ((n = node_tx_peek(&node, &p)) != 0) {
        pcc_decoder_feed(&out_dec, p, n, on_output, NULL);
        node_tx_done(&node, n);
    }
}

static void step(uint32_t us)
{
    rig_run_until(&node, rig_ns + (uint64_t)us * 1000u, 1);
    drain();
    if (node.decoder.len > PCC_MAX_FRAME || dwm_violations()) {
        abort();
    }
}

static void feed(const uint8_t *data, size_t n)
{
    node_rx(&node, data, n, (uint32_t)(rig_ns / 1000u));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static int initialised;
    if (!initialised) {
        rig_init();
        for (uint8_t t = 0; t < 4; t++) {
            rig_link_default(t, 4);
        }
        node_init(&node, 4, PCC_ROLE_RECEIVER, (uint32_t)(rig_ns / 1000u));
        initialised = 1;
    }
    node_reset(&node, (uint32_t)(rig_ns / 1000u));
    pcc_decoder_init(&out_dec);
    got_sentinel = 0;
    size_t chunk = size ? (size_t)(data[0] % 64u) + 1u : 1u;
    for (size_t i = 1; i < size; i += chunk) {
        feed(data + i, size - i < chunk ? size - i : chunk);
        step(CHUNK_STEP_US);
    }
    if (node.sf.active) {
        step(SETTLE_AFTER_US);
    }
    uint8_t hello[PCC_HEADER_BYTES + PCC_HELLO_HEAD_BYTES + PCC_TRAILER_BYTES];
    union pcc_msg m = {.hello = {.seq = SENTINEL_SEQ, .protocol_major = 1, .protocol_minor = 1}};
    feed(hello, pcc_msg_frame(PCC_HELLO_TYPE, &m, hello));
    step(CHUNK_STEP_US);
    if (!got_sentinel && node.decoder.len) {
        feed(settle, sizeof settle); /* no SOF in zeros: settles a frame the input claimed to be long */
        step(CHUNK_STEP_US);
    }
    const struct pcc_decoder_stats *s = &out_dec.stats;
    if (!got_sentinel || s->bytes_skipped || s->header_errors || s->crc_errors || s->length_errors || s->unknown_type ||
        s->payload_errors) {
        abort(); /* lost sync, or the node sent something that is not a good frame */
    }
    return 0;
}
