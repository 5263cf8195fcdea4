/* The protocol layer: the CRC vectors of PROTOCOL.md 2.1, the frame examples of 2.2 byte for
 * byte (their hex comes on stdin, "label<TAB>hex" per line, read from PROTOCOL.md by
 * tests/firmware/test_c_units.py), and the receiver's resynchronisation of 2.3. */
#include <stdlib.h>
#include <string.h>

#include "check.h"
#include "crc.h"
#include "frame.h"
#include "msg.h"

CHECK_GLOBALS;

static void test_crc_vectors(void)
{
    const uint8_t check[] = "123456789";
    CHECK_EQ(pcc_crc8(check, 9), 0xF4);
    CHECK_EQ(pcc_crc32(check, 9), 0xCBF43926u);
    uint32_t running = pcc_crc32_update(PCC_CRC32_INIT, check, 4);
    running = pcc_crc32_update(running, check + 4, 5) ^ PCC_CRC32_XOROUT;
    CHECK_EQ(running, 0xCBF43926u);
}

/* The messages PROTOCOL.md 2.2 shows, built from the values its text gives. */
static uint16_t example(const char *label, uint8_t *out)
{
    union pcc_msg m;
    static const uint8_t taps[] = {0x01, 0x00, 0xFF, 0xFF, 0x00, 0x01, 0x00, 0xFF}; /* (1 - 1j), (256 - 256j) */
    if (strncmp(label, "HELLO", 5) == 0) {
        m.hello = (struct pcc_hello){.seq = 1, .protocol_major = 1, .protocol_minor = 1};
        return pcc_msg_frame(PCC_HELLO_TYPE, &m, out);
    }
    if (strncmp(label, "ACK", 3) == 0) {
        m.ack = (struct pcc_ack){.seq = 7, .cmd_type = PCC_CONFIG_TYPE};
        return pcc_msg_frame(PCC_ACK_TYPE, &m, out);
    }
    if (strncmp(label, "START", 5) == 0) {
        m.start = (struct pcc_start){.seq = 3};
        return pcc_msg_frame(PCC_START_TYPE, &m, out);
    }
    if (strncmp(label, "SYNC", 4) == 0) {
        m.sync = (struct pcc_sync){.superframe_seq = 1, .gateway_time_us = 1700000000000000ull};
        return pcc_msg_frame(PCC_SYNC_TYPE, &m, out);
    }
    if (strncmp(label, "CIR_REPORT", 10) == 0) { /* the example of 5.8 */
        m.cir_report = (struct pcc_cir_report){
            .superframe_seq = 42, .tx_id = 0, .rx_id = 4, .rx_timestamp = 0x0123456789ull, .fp_index = 47847,
            .fp_ampl1 = 7884, .fp_ampl2 = 7782, .fp_ampl3 = 5816, .cir_pwr = 1586, .rxpacc = 118, .rxpacc_nosat = 118,
            .std_noise = 44, .lde_threshold = 1116, .window_start_tap = 737, .flags = 0, .n_taps = 2, .taps = taps,
        };
        return pcc_msg_frame(PCC_CIR_REPORT_TYPE, &m, out);
    }
    return 0;
}

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    while (*s && n < cap) {
        while (*s == ' ') {
            s++;
        }
        if (!s[0] || !s[1] || s[0] == '\n') {
            break;
        }
        char b[3] = {s[0], s[1], 0};
        out[n++] = (uint8_t)strtoul(b, NULL, 16);
        s += 2;
    }
    return n;
}

struct seen {
    unsigned n;
    uint8_t types[64];
    uint16_t lens[64];
};

static enum pcc_verdict collect(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len)
{
    struct seen *s = ctx;
    union pcc_msg m;
    enum pcc_verdict v = pcc_msg_decode(type, payload, len, &m);
    if (v == PCC_VERDICT_OK && s->n < 64) {
        s->types[s->n] = type;
        s->lens[s->n++] = len;
    }
    return v;
}

static void test_examples(void)
{
    char line[4096];
    unsigned n = 0;
    while (fgets(line, sizeof line, stdin)) {
        char *tab = strchr(line, '\t');
        if (!tab) {
            continue;
        }
        *tab = 0;
        uint8_t want[256], got[PCC_MAX_FRAME];
        size_t wn = unhex(tab + 1, want, sizeof want);
        uint16_t gn = example(line, got);
        CHECK(gn == wn && memcmp(got, want, wn) == 0, "example %s: built %u bytes, PROTOCOL.md shows %zu", line, gn, wn);
        struct pcc_decoder d;
        struct seen s = {0};
        pcc_decoder_init(&d);
        pcc_decoder_feed(&d, want, wn, collect, &s);
        CHECK(s.n == 1 && s.types[0] == want[2] && d.stats.frames_ok == 1 && d.stats.bytes_skipped == 0,
              "example %s does not decode as one good frame", line);
        n++;
    }
    CHECK(n == 5, "%u frame examples on stdin, PROTOCOL.md 2.2 has 5", n);
}

static uint16_t hello(uint16_t seq, uint8_t *out)
{
    union pcc_msg m = {.hello = {.seq = seq, .protocol_major = 1, .protocol_minor = 1}};
    return pcc_msg_frame(PCC_HELLO_TYPE, &m, out);
}

static struct pcc_decoder dec;

static struct seen feed(const uint8_t *data, size_t n, size_t chunk)
{
    struct seen s = {0};
    pcc_decoder_init(&dec);
    for (size_t i = 0; i < n; i += chunk) {
        pcc_decoder_feed(&dec, data + i, n - i < chunk ? n - i : chunk, collect, &s);
        CHECK(dec.len <= PCC_MAX_FRAME, "decoder holds %u bytes", dec.len);
    }
    return s;
}

static void test_resynchronisation(void)
{
    static uint8_t stream[3 * PCC_MAX_FRAME];
    uint8_t a[32], b[32];
    uint16_t na = hello(1, a), nb = hello(2, b);
    /* garbage, a false SOF, then two frames; byte by byte and whole */
    size_t n = 0;
    const uint8_t junk[] = {0x00, 0xA5, 0x13, 0xA5, 0x5A, 0x01, 0xFF, 0xFF, 0x00, 0x42};
    memcpy(stream, junk, sizeof junk);
    n = sizeof junk;
    memcpy(stream + n, a, na);
    n += na;
    memcpy(stream + n, b, nb);
    n += nb;
    for (size_t chunk = 1; chunk <= n; chunk = chunk * 2 + 1) {
        struct seen s = feed(stream, n, chunk);
        CHECK(s.n == 2, "chunks of %zu: %u frames, 2 expected", chunk, s.n);
        CHECK_EQ(dec.stats.bytes_skipped, sizeof junk);
        CHECK_EQ(dec.stats.bytes_in, n);
    }
    /* a damaged header: HCRC error, the frame after it still found */
    memcpy(stream, a, na);
    stream[3] ^= 0x01;
    memcpy(stream + na, b, nb);
    struct seen s = feed(stream, (size_t)na + nb, 7);
    CHECK(s.n == 1 && dec.stats.header_errors == 1, "damaged LEN: %u frames, %u header errors", s.n, dec.stats.header_errors);
    /* a damaged payload: CRC error */
    memcpy(stream, a, na);
    stream[7] ^= 0x80;
    memcpy(stream + na, b, nb);
    s = feed(stream, (size_t)na + nb, 3);
    CHECK(s.n == 1 && dec.stats.crc_errors == 1, "damaged payload: %u frames, %u CRC errors", s.n, dec.stats.crc_errors);
    /* LEN over MAX_PAYLOAD with a good HCRC */
    pcc_frame_head(stream, PCC_HELLO_TYPE, PCC_MAX_PAYLOAD + 1u);
    memcpy(stream + PCC_HEADER_BYTES, b, nb);
    s = feed(stream, PCC_HEADER_BYTES + (size_t)nb, 64);
    CHECK(s.n == 1 && dec.stats.length_errors == 1, "LEN 4161: %u frames, %u length errors", s.n, dec.stats.length_errors);
    /* a good frame inside a damaged long one (2.3: found by the next search) */
    pcc_frame_head(stream, PCC_CIR_REPORT_TYPE, 1000);
    memset(stream + PCC_HEADER_BYTES, 0x11, 1000 + PCC_TRAILER_BYTES);
    memcpy(stream + 100, b, nb);
    s = feed(stream, PCC_HEADER_BYTES + 1000u + PCC_TRAILER_BYTES, 50);
    CHECK(s.n == 1 && s.types[0] == PCC_HELLO_TYPE, "the frame inside a damaged one: %u frames", s.n);
    /* an unknown TYPE and a short payload are skipped whole and counted */
    uint8_t payload[4] = {1, 0, 1, 1};
    n = pcc_frame(stream, 0x7E, payload, 4);
    n += pcc_frame(stream + n, PCC_CONFIG_TYPE, payload, 4);
    memcpy(stream + n, b, nb);
    s = feed(stream, n + nb, 5);
    CHECK(s.n == 1 && dec.stats.unknown_type == 1 && dec.stats.length_errors == 1 && dec.stats.frames_ok == 1,
          "unknown %u short %u ok %u", dec.stats.unknown_type, dec.stats.length_errors, dec.stats.frames_ok);
    /* the largest frame, in pieces */
    pcc_frame_head(stream, 0x7D, PCC_MAX_PAYLOAD);
    memset(stream + PCC_HEADER_BYTES, 0xA5, PCC_MAX_PAYLOAD);
    pcc_frame_seal(stream);
    memcpy(stream + PCC_MAX_FRAME, b, nb);
    s = feed(stream, PCC_MAX_FRAME + (size_t)nb, 1000);
    CHECK(s.n == 1 && dec.stats.unknown_type == 1, "a 4170-byte frame of a payload of SOF0 bytes");
    /* a trailing A5 is kept for the next chunk */
    s = feed(a, (size_t)na - 1u, na);
    CHECK(s.n == 0 && dec.len == na - 1u, "a partial frame is held");
    pcc_decoder_feed(&dec, a + na - 1, 1, collect, &s);
    CHECK(s.n == 1, "the partial frame completed");
}

int main(void)
{
    test_crc_vectors();
    test_examples();
    test_resynchronisation();
    return CHECK_DONE("test_proto");
}
