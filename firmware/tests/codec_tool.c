/* The C message layer as a filter, for the tests that hold it against the Python codec:
 *
 *   codec_tool frames < hex lines   each frame decoded: its fields printed ("NAME f=v ..."), then
 *                                   "HEX <the frame the C encoder makes of them>"
 *   codec_tool stream FILE CHUNK    FILE's bytes fed in CHUNK-byte pieces: "FRAME <type> <len>" per
 *                                   good frame, then "STATS name=value ..." (PROTOCOL.md 2.4)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "frame.h"
#include "msg.h"

static void print_u8(const char *n, uint64_t v) { printf(" %s=%llu", n, (unsigned long long)v); }
static void print_i16(const char *n, int16_t v) { printf(" %s=%d", n, v); }
#define PRINT_FIELD_u8(s, name) print_u8(#name, (s)->name);
#define PRINT_FIELD_bit0(s, name) print_u8(#name, (s)->name);
#define PRINT_FIELD_u16(s, name) print_u8(#name, (s)->name);
#define PRINT_FIELD_u32(s, name) print_u8(#name, (s)->name);
#define PRINT_FIELD_u40(s, name) print_u8(#name, (s)->name);
#define PRINT_FIELD_u64(s, name) print_u8(#name, (s)->name);
#define PRINT_FIELD_i16(s, name) print_i16(#name, (s)->name);

static void print_hex(const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        printf("%02x", p[i]);
    }
}

static void print_message(uint8_t type, const union pcc_msg *m)
{
    switch (type) {
#define PRINT_CASE(NAME, name, cmd)                                        \
    case PCC_##NAME##_TYPE: {                                             \
        const struct pcc_##name *s = &m->name;                            \
        printf("%s", #NAME);                                              \
        (void)s;                                                          \
        PCC_##NAME##_FIELDS(PRINT_ONE)                                    \
        break;                                                            \
    }
#define PRINT_ONE(field, kind) PRINT_FIELD_##kind(s, field)
        PCC_MESSAGES(PRINT_CASE)
    default:
        break;
    }
    if (type == PCC_SCHEDULE_TYPE) {
        printf(" slots=[");
        for (unsigned i = 0; i < m->schedule.n_slots && i < PCC_MAX_SLOTS; i++) {
            const struct pcc_slot *sl = &m->schedule.slots[i];
            printf("%s%u:%u:%u", i ? "," : "", sl->tx_node, sl->report, (unsigned)sl->offset_us);
        }
        printf("]");
    } else if (type == PCC_CIR_REPORT_TYPE) {
        printf(" taps=");
        print_hex(m->cir_report.taps, (size_t)m->cir_report.n_taps * PCC_CIR_REPORT_ITEM_BYTES);
    }
    printf("\n");
}

static enum pcc_verdict on_frame(void *ctx, uint8_t type, const uint8_t *payload, uint16_t len)
{
    int stream_mode = *(int *)ctx;
    union pcc_msg m;
    enum pcc_verdict v = pcc_msg_decode(type, payload, len, &m);
    if (stream_mode) {
        if (v == PCC_VERDICT_OK) {
            printf("FRAME %u %u\n", type, len);
        }
        return v;
    }
    if (v != PCC_VERDICT_OK) {
        printf("VERDICT %d\n", (int)v);
        return v;
    }
    print_message(type, &m);
    static uint8_t out[PCC_MAX_FRAME];
    uint16_t n = pcc_msg_frame(type, &m, out);
    printf("HEX ");
    print_hex(out, n);
    printf("\n");
    return v;
}

static struct pcc_decoder dec;

static int frames(void)
{
    static char line[2 * PCC_MAX_FRAME + 16];
    static uint8_t bytes[PCC_MAX_FRAME + 8];
    int mode = 0;
    pcc_decoder_init(&dec);
    while (fgets(line, sizeof line, stdin)) {
        size_t n = 0;
        for (char *p = line; p[0] && p[1] && p[0] != '\n' && n < sizeof bytes; p += 2) {
            char b[3] = {p[0], p[1], 0};
            bytes[n++] = (uint8_t)strtoul(b, NULL, 16);
        }
        pcc_decoder_feed(&dec, bytes, n, on_frame, &mode);
    }
    return 0;
}

static int stream(const char *path, size_t chunk)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "codec_tool: cannot open %s\n", path);
        return 2;
    }
    static uint8_t buf[1 << 16];
    int mode = 1;
    pcc_decoder_init(&dec);
    size_t got;
    while ((got = fread(buf, 1, chunk < sizeof buf ? chunk : sizeof buf, f)) > 0) {
        pcc_decoder_feed(&dec, buf, got, on_frame, &mode);
    }
    fclose(f);
    const struct pcc_decoder_stats *s = &dec.stats;
    printf("STATS frames_ok=%u bytes_in=%u bytes_skipped=%u header_errors=%u crc_errors=%u length_errors=%u "
           "unknown_type=%u payload_errors=%u buffered=%u\n", s->frames_ok, s->bytes_in, s->bytes_skipped,
           s->header_errors, s->crc_errors, s->length_errors, s->unknown_type, s->payload_errors, dec.len);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "frames") == 0) {
        return frames();
    }
    if (argc >= 4 && strcmp(argv[1], "stream") == 0) {
        return stream(argv[2], (size_t)strtoul(argv[3], NULL, 10));
    }
    fprintf(stderr, "usage: codec_tool frames < hex-lines | codec_tool stream FILE CHUNK\n");
    return 2;
}
