/* Reading the recording export (mmap: 30 s of 14 links is about 6 MB). */
#define _POSIX_C_SOURCE 200809L
#include "recording.h"

#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

static uint16_t u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}

int recording_open(struct recording *r, const char *path, char *err, size_t err_len)
{
    memset(r, 0, sizeof *r);
    int fd = open(path, O_RDONLY);
    if (fd < 0) {
        snprintf(err, err_len, "cannot open %s", path);
        return -1;
    }
    struct stat st;
    if (fstat(fd, &st) != 0 || st.st_size < (off_t)REC_HEAD_BYTES) {
        snprintf(err, err_len, "%s: too short for a recording", path);
        close(fd);
        return -1;
    }
    void *m = mmap(NULL, (size_t)st.st_size, PROT_READ, MAP_PRIVATE, fd, 0);
    close(fd);
    if (m == MAP_FAILED) {
        snprintf(err, err_len, "cannot map %s", path);
        return -1;
    }
    const uint8_t *b = m;
    r->base = b;
    r->size = (size_t)st.st_size;
    if (memcmp(b, REC_MAGIC, 8) != 0) {
        snprintf(err, err_len, "%s: not a recording export (magic %s expected)", path, REC_MAGIC);
        return -1;
    }
    r->n_frames = (uint32_t)u16(b + 8) | ((uint32_t)u16(b + 10) << 16);
    r->n_links = u16(b + 12);
    r->n_taps = u16(b + 14);
    r->first_path_tap = u16(b + 16);
    r->n_nodes = b[18];
    if (r->n_links > REC_MAX_LINKS || r->n_nodes > REC_MAX_NODES || r->n_frames == 0) {
        snprintf(err, err_len, "%s: %u links, %u nodes, %u frames: outside what node-host reads", path,
                 (unsigned)r->n_links, (unsigned)r->n_nodes, (unsigned)r->n_frames);
        return -1;
    }
    const uint8_t *p = b + REC_HEAD_BYTES;
    for (unsigned i = 0; i < r->n_nodes; i++, p += 2) {
        r->node_id[i] = p[0];
        r->node_role[i] = p[1];
    }
    for (unsigned i = 0; i < r->n_links; i++, p += 2) {
        r->link_tx[i] = p[0];
        r->link_rx[i] = p[1];
    }
    r->frames = p;
    r->record_bytes = REC_RECORD_HEAD_BYTES + 4u * r->n_taps;
    r->frame_bytes = REC_FRAME_HEAD_BYTES + r->n_links * r->record_bytes;
    size_t need = (size_t)(p - b) + (size_t)r->n_frames * r->frame_bytes;
    if (need != r->size) {
        snprintf(err, err_len, "%s: %zu bytes, the header announces %zu", path, r->size, need);
        return -1;
    }
    return 0;
}

int recording_link(const struct recording *r, uint8_t tx, uint8_t rx)
{
    for (int pass = 0; pass < 2; pass++) {
        for (unsigned i = 0; i < r->n_links; i++) {
            uint8_t a = pass ? rx : tx, c = pass ? tx : rx;
            if (r->link_tx[i] == a && r->link_rx[i] == c) {
                return (int)i;
            }
        }
    }
    return -1;
}

void recording_get(const struct recording *r, uint32_t frame, int link, struct rec_link *out)
{
    const uint8_t *p = r->frames + (size_t)(frame % r->n_frames) * r->frame_bytes + REC_FRAME_HEAD_BYTES +
                       (size_t)link * r->record_bytes;
    out->lost = p[0];
    out->fp_index = u16(p + 2);
    out->fp_ampl1 = u16(p + 4);
    out->fp_ampl2 = u16(p + 6);
    out->fp_ampl3 = u16(p + 8);
    out->cir_pwr = u16(p + 10);
    out->rxpacc = u16(p + 12);
    out->rxpacc_nosat = u16(p + 14);
    out->std_noise = u16(p + 16);
    out->lde_threshold = u16(p + 18);
    out->window_start_tap = u16(p + 20);
    out->taps = p + REC_RECORD_HEAD_BYTES;
}
