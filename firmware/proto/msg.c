/* Generic message dispatch over the generated dictionary. */
#include "msg.h"

#include <string.h>

enum pcc_verdict pcc_msg_decode(uint8_t type, const uint8_t *payload, uint16_t len, union pcc_msg *out)
{
    int r;
    switch (type) {
#define PCC_DECODE_CASE(NAME, name, cmd) \
    case PCC_##NAME##_TYPE:              \
        r = pcc_##name##_decode(payload, len, &out->name); \
        break;
        PCC_MESSAGES(PCC_DECODE_CASE)
#undef PCC_DECODE_CASE
    default:
        return PCC_VERDICT_UNKNOWN_TYPE;
    }
    if (r == PCC_ERR_SHORT) {
        return PCC_VERDICT_SHORT;
    }
    return r == 0 ? PCC_VERDICT_OK : PCC_VERDICT_BAD_PAYLOAD;
}

uint16_t pcc_msg_frame(uint8_t type, const union pcc_msg *msg, uint8_t *out)
{
    uint8_t *payload = out + PCC_HEADER_BYTES;
    uint16_t n;
    switch (type) {
#define PCC_ENCODE_CASE(NAME, name, cmd) \
    case PCC_##NAME##_TYPE:              \
        n = pcc_##name##_encode(&msg->name, payload); \
        break;
        PCC_MESSAGES(PCC_ENCODE_CASE)
#undef PCC_ENCODE_CASE
    default:
        return 0;
    }
    if (n == 0) {
        return 0; /* the encoder refused it (more SCHEDULE slots than PCC_MAX_SLOTS) */
    }
    if (type == PCC_CIR_REPORT_TYPE) { /* the variable part the encoder leaves to its caller */
        uint32_t taps = (uint32_t)msg->cir_report.n_taps * PCC_CIR_REPORT_ITEM_BYTES;
        if (n + taps > PCC_MAX_PAYLOAD) {
            return 0;
        }
        memmove(payload + n, msg->cir_report.taps, taps);
        n = (uint16_t)(n + taps);
    }
    pcc_frame_head(out, type, n);
    return pcc_frame_seal(out);
}

int pcc_msg_is_command(uint8_t type)
{
    switch (type) {
#define PCC_COMMAND_CASE(NAME, name, cmd) \
    case PCC_##NAME##_TYPE:               \
        return cmd;
        PCC_MESSAGES(PCC_COMMAND_CASE)
#undef PCC_COMMAND_CASE
    default:
        return 0;
    }
}
