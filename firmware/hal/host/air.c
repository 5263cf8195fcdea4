#include "air.h"

#include "node.h"

int air_from_recording(void *recording, const struct radio_expect *e, struct dwm_frame *out)
{
    const struct recording *r = recording;
    int link = recording_link(r, e->tx_node, e->rx_node);
    if (link < 0) {
        return -1; /* no such link: nobody the receiver can hear transmits in that slot */
    }
    struct rec_link l;
    recording_get(r, e->superframe_seq, link, &l);
    *out = (struct dwm_frame){
        .lost = l.lost, .fp_index = l.fp_index, .fp_ampl1 = l.fp_ampl1, .fp_ampl2 = l.fp_ampl2,
        .fp_ampl3 = l.fp_ampl3, .cir_pwr = l.cir_pwr, .rxpacc = l.rxpacc, .rxpacc_nosat = l.rxpacc_nosat,
        .std_noise = l.std_noise, .lde_threshold = l.lde_threshold, .window_start_tap = l.window_start_tap,
        .n_taps = r->n_taps, .taps = l.taps, .payload_len = NODE_BLINK_BYTES,
    };
    node_blink(e->tx_node, e->superframe_seq, out->payload);
    return 0;
}
