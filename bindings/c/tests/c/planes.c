/* The C front end of the four-way parity test (bindings/python/tests/test_front_ends.py): factorizes
 * a clip with the options given and writes every output the CLI writes.
 * Usage: planes DIR COUNT WEIGHTS CONFIG STEPS SEED BATCH DILATION DOT_RADIUS R,G,B FPS
 * DIR holds frame_<i>.rgb and mask_<i>.rgb (packed RGB8) and size.txt ("W H"); writes
 * DIR/out/<i>.<plane> for env, agent, alpha, mask, raw and abstraction, and DIR/out/points.txt. */
#include "helpers.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef vidm_status (*plane_fn)(const vidm_result *, const uint8_t **, size_t *);

int main(int argc, char **argv) {
    if (argc != 12) {
        fprintf(stderr, "usage: %s DIR COUNT WEIGHTS CONFIG STEPS SEED BATCH DILATION DOT_RADIUS R,G,B FPS\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];
    size_t count = (size_t)atoi(argv[2]);
    unsigned w = 0, h = 0;
    read_size(dir, &w, &h);

    vidm_options opts = vidm_options_default();
    opts.weights = argv[3];
    opts.config = argv[4];
    opts.steps = (uint32_t)atoi(argv[5]);
    opts.seed = (uint64_t)strtoull(argv[6], NULL, 10);
    opts.batch = (uint32_t)atoi(argv[7]);
    opts.dilation = (uint32_t)atoi(argv[8]);
    opts.dot_radius = (uint32_t)atoi(argv[9]);
    unsigned r = 0, g = 0, b = 0;
    if (sscanf(argv[10], "%u,%u,%u", &r, &g, &b) != 3) {
        fprintf(stderr, "R,G,B: %s\n", argv[10]);
        return 2;
    }
    opts.dot_colour[0] = (uint8_t)r, opts.dot_colour[1] = (uint8_t)g, opts.dot_colour[2] = (uint8_t)b;
    opts.fps = atof(argv[11]);
    vidm_factorizer *f = NULL;
    CHECK(vidm_factorizer_new(&opts, &f));

    vidm_image *frames = calloc(count, sizeof *frames), *masks = calloc(count, sizeof *masks);
    for (size_t i = 0; i < count; i++) {
        frames[i] = (vidm_image){read_plane(dir, "frame", (int)i, (size_t)w * h * 3), w, h, (size_t)w * 3, VIDM_RGB8};
        masks[i] = (vidm_image){read_plane(dir, "mask", (int)i, (size_t)w * h * 3), w, h, (size_t)w * 3, VIDM_RGB8};
    }
    vidm_results *results = NULL;
    CHECK(vidm_factorize_clip(f, frames, masks, count, &results));

    char name[64];
    const char *plane_names[] = {"env", "agent", "alpha", "mask", "raw", "abstraction"};
    plane_fn planes[] = {vidm_result_env, vidm_result_agent, vidm_result_alpha, vidm_result_mask, vidm_result_raw,
                         vidm_result_abstraction};
    char points[4096] = "";
    for (size_t i = 0; i < count; i++) {
        const vidm_result *res = NULL;
        size_t frame = 0;
        CHECK(vidm_results_get(results, i, &res));
        CHECK(vidm_result_frame(res, &frame));
        for (size_t p = 0; p < sizeof planes / sizeof planes[0]; p++) {
            const uint8_t *data = NULL;
            size_t len = 0;
            CHECK(planes[p](res, &data, &len));
            snprintf(name, sizeof name, "out/%zu.%s", frame, plane_names[p]);
            write_file(dir, name, data, len);
        }
        uint8_t has = 0;
        uint32_t x = 0, y = 0;
        CHECK(vidm_result_point(res, &has, &x, &y));
        size_t used = strlen(points);
        if (has)
            snprintf(points + used, sizeof points - used, "%u %u\n", x, y);
        else
            snprintf(points + used, sizeof points - used, "-\n");
    }
    write_file(dir, "out/points.txt", (const unsigned char *)points, strlen(points));
    CHECK(vidm_results_free(results));
    CHECK(vidm_factorizer_free(f));
    for (size_t i = 0; i < count; i++)
        free((void *)frames[i].data), free((void *)masks[i].data);
    free(frames), free(masks);
    return 0;
}
