/* Factorizes a clip through the C ABI. Usage: clip DIR COUNT STEPS SEED
 * DIR holds frame_<i>.rgb and mask_<i>.rgb (packed RGB8) and size.txt ("W H"). Writes DIR/env.bin:
 * every frame's env plane of vidm_factorize_clip, in frame order. Checks on the way (exit 1 on a
 * mismatch): vidm_factorize of the last frame equals the clip's; the same clip given as BGR8 frames
 * with a padded stride and MONO8 masks gives the same bytes; a stream of the clip runs, its
 * per-push timings printed as "push i: preprocess .. encode .. sample .. decode .. ms". */
#include "helpers.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The env planes of a clip, concatenated (the caller frees them). */
static unsigned char *clip_env(vidm_factorizer *f, const vidm_image *frames, const vidm_image *masks, size_t count,
                               size_t *len) {
    vidm_results *results = NULL;
    CHECK(vidm_factorize_clip(f, frames, masks, count, &results));
    size_t n = 0;
    CHECK(vidm_results_len(results, &n));
    if (n != count) {
        fprintf(stderr, "%zu results for %zu frames\n", n, count);
        exit(1);
    }
    unsigned char *all = NULL;
    *len = 0;
    for (size_t i = 0; i < n; i++) {
        const vidm_result *r = NULL;
        const uint8_t *env = NULL;
        size_t bytes = 0;
        CHECK(vidm_results_get(results, i, &r));
        CHECK(vidm_result_env(r, &env, &bytes));
        all = realloc(all, *len + bytes);
        memcpy(all + *len, env, bytes);
        *len += bytes;
    }
    CHECK(vidm_results_free(results));
    return all;
}

int main(int argc, char **argv) {
    if (argc != 5) {
        fprintf(stderr, "usage: %s DIR COUNT STEPS SEED\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];
    size_t count = (size_t)atoi(argv[2]);
    unsigned w = 0, h = 0;
    read_size(dir, &w, &h);
    printf("vidm %s\n", vidm_version());

    vidm_options opts = vidm_options_default();
    opts.steps = (uint32_t)atoi(argv[3]);
    opts.seed = (uint64_t)strtoull(argv[4], NULL, 10);
    vidm_factorizer *f = NULL;
    CHECK(vidm_factorizer_new(&opts, &f)); /* weights NULL: the bundled tiny model */

    vidm_image *frames = calloc(count, sizeof *frames), *masks = calloc(count, sizeof *masks);
    vidm_image *bgr = calloc(count, sizeof *bgr), *mono = calloc(count, sizeof *mono);
    size_t stride = w * 3 + 13; /* a padded row, as a ROS image's step may be */
    for (size_t i = 0; i < count; i++) {
        unsigned char *rgb = read_plane(dir, "frame", (int)i, (size_t)w * h * 3);
        unsigned char *mask = read_plane(dir, "mask", (int)i, (size_t)w * h * 3);
        frames[i] = (vidm_image){rgb, w, h, (size_t)w * 3, VIDM_RGB8};
        masks[i] = (vidm_image){mask, w, h, (size_t)w * 3, VIDM_RGB8};
        unsigned char *b = malloc(stride * h), *m = malloc((size_t)w * h);
        memset(b, 0xAB, stride * h);
        for (size_t y = 0; y < h; y++)
            for (size_t x = 0; x < w; x++) {
                const unsigned char *p = rgb + (y * w + x) * 3;
                unsigned char *q = b + y * stride + x * 3;
                q[0] = p[2], q[1] = p[1], q[2] = p[0];
                m[y * w + x] = mask[(y * w + x) * 3];
            }
        bgr[i] = (vidm_image){b, w, h, stride, VIDM_BGR8};
        mono[i] = (vidm_image){m, w, h, w, VIDM_MONO8};
    }

    size_t len = 0, len2 = 0;
    unsigned char *env = clip_env(f, frames, masks, count, &len);
    write_file(dir, "env.bin", env, len);

    unsigned char *env_bgr = clip_env(f, bgr, mono, count, &len2);
    if (len2 != len || memcmp(env, env_bgr, len) != 0) {
        fprintf(stderr, "BGR8 frames with a padded stride and MONO8 masks gave other bytes than RGB8\n");
        return 1;
    }

    vidm_result *last = NULL;
    const uint8_t *one = NULL;
    size_t one_len = 0;
    CHECK(vidm_factorize(f, frames, masks, count, count - 1, &last));
    CHECK(vidm_result_env(last, &one, &one_len));
    if (one_len * count != len || memcmp(one, env + len - one_len, one_len) != 0) {
        fprintf(stderr, "vidm_factorize of the last frame differs from vidm_factorize_clip's\n");
        return 1;
    }
    unsigned char has = 0;
    uint32_t px = 0, py = 0;
    CHECK(vidm_result_point(last, &has, &px, &py));
    printf("last frame: point %s (%u, %u)\n", has ? "at" : "none", px, py);
    CHECK(vidm_result_free(last));

    vidm_stream *stream = NULL;
    CHECK(vidm_stream_new(f, 30.0, &stream));
    for (size_t i = 0; i < count; i++) {
        vidm_result *r = NULL;
        vidm_timings t;
        CHECK(vidm_stream_push(stream, &bgr[i], &mono[i], &r));
        CHECK(vidm_result_timings(r, &t));
        printf("push %zu: preprocess %.3f encode %.3f sample %.3f decode %.3f ms\n", i, t.preprocess_ms, t.encode_ms,
               t.sample_ms, t.decode_ms);
        CHECK(vidm_result_free(r));
    }
    CHECK(vidm_stream_free(stream));
    CHECK(vidm_factorizer_free(f));
    printf("ok: %zu frames, %zu env bytes\n", count, len);
    return 0;
}
