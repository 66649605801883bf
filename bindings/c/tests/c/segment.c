/* Frames alone through the C ABI: a factorizer with options.segmenter, masks NULL.
 * Usage: segment DIR COUNT STEPS SEED SEGMENTER SEG_SIZE
 * DIR holds frame_<i>.rgb (packed RGB8) and size.txt ("W H"). Writes DIR/env.bin and DIR/mask.bin:
 * every frame's env and M_agent planes of vidm_factorize_clip, in frame order. Checks on the way
 * (exit 1 on a mismatch): a stream of the same frames pushed with NULL masks gives the same env
 * bytes (the clip is longer than one sample, so its context is the stream's); every result's
 * segment_ms is positive; masks given beside the segmenter are refused; vidm_adapter_info names
 * an adapter. */
#include "helpers.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: %s DIR COUNT STEPS SEED SEGMENTER SEG_SIZE\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];
    size_t count = (size_t)atoi(argv[2]);
    unsigned w = 0, h = 0;
    read_size(dir, &w, &h);

    const char *info = NULL;
    CHECK(vidm_adapter_info(NULL, &info));
    if (info == NULL || strstr(info, "adapter") == NULL) {
        fprintf(stderr, "vidm_adapter_info: \"%s\"\n", info ? info : "(NULL)");
        return 1;
    }

    vidm_options opts = vidm_options_default();
    opts.steps = (uint32_t)atoi(argv[3]);
    opts.seed = (uint64_t)strtoull(argv[4], NULL, 10);
    opts.segmenter = argv[5];
    opts.seg_size = (uint32_t)atoi(argv[6]);
    vidm_factorizer *f = NULL;
    CHECK(vidm_factorizer_new(&opts, &f)); /* weights NULL: the bundled tiny model */

    vidm_image *frames = calloc(count, sizeof *frames);
    for (size_t i = 0; i < count; i++)
        frames[i] = (vidm_image){read_plane(dir, "frame", (int)i, (size_t)w * h * 3), w, h, (size_t)w * 3, VIDM_RGB8};

    vidm_result *r = NULL;
    if (vidm_factorize(f, frames, frames, count, 0, &r) != VIDM_ERR_INVALID_ARGUMENT ||
        strstr(vidm_last_error(), "masks given to a factorizer with a segmenter") == NULL) {
        fprintf(stderr, "masks beside a segmenter were not refused: \"%s\"\n", vidm_last_error());
        return 1;
    }

    vidm_results *results = NULL;
    CHECK(vidm_factorize_clip(f, frames, NULL, count, &results));
    size_t n = 0, plane = 0, side = 0;
    CHECK(vidm_results_len(results, &n));
    unsigned char *env = NULL, *mask = NULL;
    for (size_t i = 0; i < n; i++) {
        const vidm_result *one = NULL;
        const uint8_t *data = NULL;
        size_t len = 0;
        vidm_timings t;
        CHECK(vidm_results_get(results, i, &one));
        CHECK(vidm_result_env(one, &data, &len));
        env = realloc(env, (i + 1) * len);
        memcpy(env + i * len, data, len);
        plane = len;
        CHECK(vidm_result_mask(one, &data, &len));
        mask = realloc(mask, (i + 1) * len);
        memcpy(mask + i * len, data, len);
        side = len;
        CHECK(vidm_result_timings(one, &t));
        if (!(t.segment_ms > 0.0)) {
            fprintf(stderr, "result %zu: segment_ms %f\n", i, t.segment_ms);
            return 1;
        }
        if (i == 0)
            printf("clip: preprocess %.3f segment %.3f encode %.3f sample %.3f decode %.3f ms\n", t.preprocess_ms,
                   t.segment_ms, t.encode_ms, t.sample_ms, t.decode_ms);
    }
    CHECK(vidm_results_free(results));
    write_file(dir, "env.bin", env, n * plane);
    write_file(dir, "mask.bin", mask, n * side);

    vidm_stream *stream = NULL;
    CHECK(vidm_stream_new(f, 30.0, &stream));
    for (size_t i = 0; i < count; i++) {
        const uint8_t *data = NULL;
        size_t len = 0;
        vidm_timings t;
        CHECK(vidm_stream_push(stream, &frames[i], NULL, &r));
        CHECK(vidm_result_env(r, &data, &len));
        CHECK(vidm_result_timings(r, &t));
        if (len != plane || memcmp(data, env + i * plane, len) != 0 || !(t.segment_ms > 0.0)) {
            fprintf(stderr, "stream push %zu differs from the clip's frame (segment_ms %f)\n", i, t.segment_ms);
            return 1;
        }
        CHECK(vidm_result_free(r));
    }
    CHECK(vidm_stream_free(stream));
    CHECK(vidm_factorizer_free(f));
    printf("ok: %zu frames, %zu env bytes\n", count, n * plane);
    return 0;
}
