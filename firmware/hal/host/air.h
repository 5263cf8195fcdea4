/* The simulated air of the host build: what a receiver hears in a slot is that slot's link in
 * the superframe the SYNC numbered, frame `superframe_seq mod n_frames` of the recording, and
 * the blink the slot's transmitter sends (built by the firmware's own node_blink). As in the
 * Python emulator's world, every receiver hears every scheduled transmitter the recording has a
 * link for, whether or not that node's process runs. */
#ifndef HOST_AIR_H
#define HOST_AIR_H

#include "dw1000_model.h"
#include "recording.h"

int air_from_recording(void *recording, const struct radio_expect *expect, struct dwm_frame *out);

#endif
