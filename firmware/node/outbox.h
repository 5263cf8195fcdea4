/* The serial transmit buffer: whole frames in, any number of bytes out to the UART's DMA. */
#ifndef NODE_OUTBOX_H
#define NODE_OUTBOX_H

#include <stdint.h>

/* PROTOCOL.md 6: node 4 sends 1,616 report bytes per 25 ms superframe at 921,600 baud (17.5 ms
 * on the wire); 8 KiB hold about four superframes of it, or one 1016-tap report. */
#define OUTBOX_BYTES 8192u

struct outbox {
    uint16_t head; /* next byte to send */
    uint16_t used;
    uint8_t buf[OUTBOX_BYTES];
};

void outbox_init(struct outbox *o);
uint16_t outbox_free(const struct outbox *o);
/* Append a whole frame, or nothing: 0, or -1 when it does not fit. */
int outbox_put(struct outbox *o, const uint8_t *data, uint16_t len);
/* The next contiguous bytes to send; returns their number. */
uint16_t outbox_peek(const struct outbox *o, const uint8_t **data);
void outbox_consume(struct outbox *o, uint16_t len);

#endif
