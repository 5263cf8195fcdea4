/* Framing (PROTOCOL.md section 2): SOF, TYPE, LEN, HCRC, PAYLOAD, CRC; and the receiver that
 * finds frames in any byte stream and resynchronises after any damage (2.3).
 *
 * The layer knows nothing of message semantics: a good frame goes to a handler (the message
 * layer), whose verdict the decoder counts in the statistics of 2.4. */
#ifndef PCC_FRAME_H
#define PCC_FRAME_H

#include <stddef.h>
#include <stdint.h>

#include "pcc_protocol.h"

/* The 6-byte header for a payload of `len` bytes that the caller puts at out + 6. */
void pcc_frame_head(uint8_t *out, uint8_t type, uint16_t len);
/* Writes the CRC-32 behind the payload of a frame whose header is at `frame`; returns the whole
 * frame's length (10 + payload). Header and payload may be written in any order before it. */
uint16_t pcc_frame_seal(uint8_t *frame);
/* Header, a copy of the payload and the CRC in one call; `out` holds 10 + len bytes. */
uint16_t pcc_frame(uint8_t *out, uint8_t type, const uint8_t *payload, uint16_t len);

/* What the message layer says of a good frame (section 2.3's last paragraph). */
enum pcc_verdict {
    PCC_VERDICT_OK = 0,
    PCC_VERDICT_UNKNOWN_TYPE, /* skipped whole, counted `unknown_type` */
    PCC_VERDICT_SHORT,        /* payload shorter than its layout: `length_errors` */
    PCC_VERDICT_BAD_PAYLOAD,  /* good CRC, impossible field: `payload_errors` */
};
typedef enum pcc_verdict (*pcc_frame_handler)(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len);

/* The counters of PROTOCOL.md 2.4, named as the Python codec's DecoderStats; they only grow. */
struct pcc_decoder_stats {
    uint32_t frames_ok;
    uint32_t bytes_in;
    uint32_t bytes_skipped;
    uint32_t header_errors;
    uint32_t crc_errors;
    uint32_t length_errors;
    uint32_t unknown_type;
    uint32_t payload_errors;
};

/* Holds at most one maximal frame: the buffer is all the memory it needs (2.3). */
struct pcc_decoder {
    uint16_t len; /* bytes held in buf */
    struct pcc_decoder_stats stats;
    uint8_t buf[PCC_MAX_FRAME];
};

void pcc_decoder_init(struct pcc_decoder *d);
/* Feed any chunk of the stream; `handler` is called once per good frame, in stream order.
 * Never fails and never holds more than PCC_MAX_FRAME bytes, whatever the input. */
void pcc_decoder_feed(struct pcc_decoder *d, const uint8_t *data, size_t n, pcc_frame_handler handler, void *ctx);

#endif
