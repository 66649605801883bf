/* What the C test programs share: a status check that exits with vidm_last_error(), and the files
 * the Rust side hands them (DIR/size.txt, packed planes DIR/<name>_<i>.rgb) and reads back. */
#ifndef VIDM_TEST_HELPERS_H
#define VIDM_TEST_HELPERS_H

#include "vidm.h"

#include <stdio.h>
#include <stdlib.h>

#define CHECK(call)                                                                     \
    do {                                                                                \
        vidm_status s_ = (call);                                                        \
        if (s_ != VIDM_OK) {                                                            \
            fprintf(stderr, "%s:%d: %s: status %d: %s\n", __FILE__, __LINE__, #call, s_, \
                    vidm_last_error());                                                 \
            exit(1);                                                                    \
        }                                                                               \
    } while (0)

/* The frame size in DIR/size.txt ("W H"). */
static inline void read_size(const char *dir, unsigned *w, unsigned *h) {
    char path[4096];
    snprintf(path, sizeof path, "%s/size.txt", dir);
    FILE *sz = fopen(path, "r");
    if (!sz || fscanf(sz, "%u %u", w, h) != 2) {
        fprintf(stderr, "cannot read %s\n", path);
        exit(1);
    }
    fclose(sz);
}

/* The `want` bytes of DIR/<name>_<i>.rgb (the caller frees them). */
static inline unsigned char *read_plane(const char *dir, const char *name, int i, size_t want) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s_%d.rgb", dir, name, i);
    FILE *f = fopen(path, "rb");
    unsigned char *buf = malloc(want);
    if (!f || !buf || fread(buf, 1, want, f) != want) {
        fprintf(stderr, "cannot read %zu bytes from %s\n", want, path);
        exit(1);
    }
    fclose(f);
    return buf;
}

/* DIR/<name> holding `len` bytes of `data`. */
static inline void write_file(const char *dir, const char *name, const unsigned char *data, size_t len) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *out = fopen(path, "wb");
    if (!out || fwrite(data, 1, len, out) != len || fclose(out) != 0) {
        fprintf(stderr, "cannot write %s\n", path);
        exit(1);
    }
}

#endif
