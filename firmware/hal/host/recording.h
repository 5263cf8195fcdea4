/* A simulated recording as node-host reads it: the export written by
 * `python -m pcc.firmware_protocol.emulator.recording export` (that module documents the format):
 * per superframe and link, the registers the DW1000 would hold and the accumulator window. */
#ifndef HOST_RECORDING_H
#define HOST_RECORDING_H

#include <stddef.h>
#include <stdint.h>

#define REC_MAGIC "PCCREC01"
#define REC_MAX_LINKS 64u
#define REC_MAX_NODES 32u
#define REC_HEAD_BYTES 20u
#define REC_FRAME_HEAD_BYTES 12u /* f32 x, f32 y, u8 present, 3 reserved */
#define REC_RECORD_HEAD_BYTES 24u

struct recording {
    const uint8_t *base;
    size_t size;
    uint32_t n_frames;
    uint16_t n_links, n_taps, first_path_tap;
    uint8_t n_nodes;
    uint8_t node_id[REC_MAX_NODES], node_role[REC_MAX_NODES];
    uint8_t link_tx[REC_MAX_LINKS], link_rx[REC_MAX_LINKS];
    const uint8_t *frames;
    size_t record_bytes, frame_bytes;
};

/* One link of one superframe, as stored. */
struct rec_link {
    uint8_t lost;
    uint16_t fp_index, fp_ampl1, fp_ampl2, fp_ampl3, cir_pwr, rxpacc, rxpacc_nosat, std_noise, lde_threshold;
    uint16_t window_start_tap;
    const uint8_t *taps; /* n_taps x 4 bytes */
};

/* Map the file; 0, or -1 with a reason in `err`. */
int recording_open(struct recording *r, const char *path, char *err, size_t err_len);
/* The index of link tx-rx, or of rx-tx (the channel is reciprocal), or -1. */
int recording_link(const struct recording *r, uint8_t tx, uint8_t rx);
void recording_get(const struct recording *r, uint32_t frame, int link, struct rec_link *out);

#endif
