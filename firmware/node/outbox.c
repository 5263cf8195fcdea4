/* A byte ring: frames wrap around the end; the UART sends the two pieces one after the other. */
#include "outbox.h"

#include <string.h>

void outbox_init(struct outbox *o)
{
    o->head = 0;
    o->used = 0;
}

uint16_t outbox_free(const struct outbox *o)
{
    return (uint16_t)(OUTBOX_BYTES - o->used);
}

int outbox_put(struct outbox *o, const uint8_t *data, uint16_t len)
{
    if (len > outbox_free(o)) {
        return -1;
    }
    uint16_t tail = (uint16_t)((o->head + o->used) % OUTBOX_BYTES);
    uint16_t first = (uint16_t)(OUTBOX_BYTES - tail);
    if (first > len) {
        first = len;
    }
    memcpy(o->buf + tail, data, first);
    memcpy(o->buf, data + first, (size_t)(len - first));
    o->used = (uint16_t)(o->used + len);
    return 0;
}

uint16_t outbox_peek(const struct outbox *o, const uint8_t **data)
{
    *data = o->buf + o->head;
    uint16_t contiguous = (uint16_t)(OUTBOX_BYTES - o->head);
    return o->used < contiguous ? o->used : contiguous;
}

void outbox_consume(struct outbox *o, uint16_t len)
{
    if (len > o->used) {
        len = o->used;
    }
    o->head = (uint16_t)((o->head + len) % OUTBOX_BYTES);
    o->used = (uint16_t)(o->used - len);
}
