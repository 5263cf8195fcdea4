/* Frames in and out. The receiver follows PROTOCOL.md 2.3 step by step, so its statistics equal
 * those of firmware_protocol/wire/codec.py's StreamDecoder on the same bytes (the differential
 * test in tests/firmware/ compares them). */
#include "frame.h"

#include <string.h>

#include "crc.h"

void pcc_frame_head(uint8_t *out, uint8_t type, uint16_t len)
{
    out[0] = PCC_SOF0;
    out[1] = PCC_SOF1;
    out[2] = type;
    pcc_put_u16(out + 3, len);
    out[5] = pcc_crc8(out + 2, 3);
}

uint16_t pcc_frame_seal(uint8_t *frame)
{
    uint16_t len = pcc_get_u16(frame + 3);
    uint16_t body = (uint16_t)(PCC_HEADER_BYTES - 2u + len); /* TYPE, LEN, HCRC, PAYLOAD */
    pcc_put_u32(frame + 2 + body, pcc_crc32(frame + 2, body));
    return (uint16_t)(body + 2u + PCC_TRAILER_BYTES);
}

uint16_t pcc_frame(uint8_t *out, uint8_t type, const uint8_t *payload, uint16_t len)
{
    pcc_frame_head(out, type, len);
    if (len) {
        memmove(out + PCC_HEADER_BYTES, payload, len);
    }
    return pcc_frame_seal(out);
}

void pcc_decoder_init(struct pcc_decoder *d)
{
    memset(d, 0, sizeof *d);
}

/* The next "A5 5A" at or after `from`, or `len` when there is none. */
static size_t find_sof(const uint8_t *buf, size_t from, size_t len)
{
    while (from + 1 < len) {
        const uint8_t *p = memchr(buf + from, PCC_SOF0, len - from - 1); /* libc's word-wide search */
        if (!p) {
            break;
        }
        size_t i = (size_t)(p - buf);
        if (buf[i + 1] == PCC_SOF1) {
            return i;
        }
        from = i + 1;
    }
    return len;
}

/* One pass over the buffer; returns how many leading bytes are settled (may be dropped). */
static size_t scan(struct pcc_decoder *d, pcc_frame_handler handler, void *ctx)
{
    struct pcc_decoder_stats *st = &d->stats;
    const uint8_t *buf = d->buf;
    size_t len = d->len;
    size_t pos = 0;
    for (;;) {
        size_t i = find_sof(buf, pos, len);
        if (i == len) {
            /* keep a trailing SOF0: it may begin a frame split across chunks */
            size_t keep = (len > pos && buf[len - 1] == PCC_SOF0) ? 1u : 0u;
            st->bytes_skipped += (uint32_t)(len - pos - keep);
            pos = len - keep;
            break;
        }
        st->bytes_skipped += (uint32_t)(i - pos);
        pos = i;
        if (len - i < PCC_HEADER_BYTES) {
            break;
        }
        if (pcc_crc8(buf + i + 2, 3) != buf[i + 5]) { /* step 2: drop the A5 only */
            st->header_errors++;
            st->bytes_skipped++;
            pos = i + 1;
            continue;
        }
        uint16_t plen = pcc_get_u16(buf + i + 3);
        if (plen > PCC_MAX_PAYLOAD) {
            st->length_errors++;
            st->bytes_skipped++;
            pos = i + 1;
            continue;
        }
        size_t end = i + PCC_HEADER_BYTES + plen + PCC_TRAILER_BYTES;
        if (end > len) {
            break;
        }
        if (pcc_crc32(buf + i + 2, end - 4 - (i + 2)) != pcc_get_u32(buf + end - 4)) { /* step 3 */
            st->crc_errors++;
            st->bytes_skipped++;
            pos = i + 1;
            continue;
        }
        enum pcc_verdict v = handler ? handler(ctx, buf[i + 2], buf + i + PCC_HEADER_BYTES, plen) : PCC_VERDICT_OK;
        switch (v) {
        case PCC_VERDICT_OK:
            st->frames_ok++;
            break;
        case PCC_VERDICT_UNKNOWN_TYPE:
            st->unknown_type++;
            st->bytes_skipped += (uint32_t)(end - i);
            break;
        case PCC_VERDICT_SHORT:
            st->length_errors++;
            st->bytes_skipped += (uint32_t)(end - i);
            break;
        default:
            st->payload_errors++;
            st->bytes_skipped += (uint32_t)(end - i);
            break;
        }
        pos = end;
    }
    return pos;
}

void pcc_decoder_feed(struct pcc_decoder *d, const uint8_t *data, size_t n, pcc_frame_handler handler, void *ctx)
{
    while (n > 0) {
        size_t take = sizeof d->buf - d->len;
        if (take > n) {
            take = n;
        }
        memcpy(d->buf + d->len, data, take);
        d->len = (uint16_t)(d->len + take);
        d->stats.bytes_in += (uint32_t)take;
        data += take;
        n -= take;
        size_t pos = scan(d, handler, ctx);
        if (pos == 0 && d->len == sizeof d->buf) {
            /* cannot happen (a full buffer always holds a settled frame), but never stall */
            pos = 1;
            d->stats.bytes_skipped++;
        }
        if (pos) {
            memmove(d->buf, d->buf + pos, d->len - pos);
            d->len = (uint16_t)(d->len - pos);
        }
    }
}
