/* vidm_factorize, vidm_factorize_clip, vidm_results_get and vidm_stream_new / vidm_stream_push:
 * every count, index, fps and image field at the probe values (probe.h), on the temporal baseline. */
#include "probe.h"

enum { W = 40, H = 30, N = 4 };
static unsigned char pixels[W * H * 4], grey[W * H];
static vidm_image frames[N], masks[N];

static void reset(void) {
    for (int i = 0; i < N; i++) {
        frames[i] = (vidm_image){pixels, W, H, W * 3, VIDM_RGB8};
        masks[i] = (vidm_image){grey, W, H, W, VIDM_MONO8};
    }
}

static void factorize(vidm_factorizer *f, const char *what, double value, size_t count, size_t target) {
    vidm_result *r = NULL;
    vidm_results *rs = NULL;
    probe(what, value, vidm_factorize(f, frames, masks, count, target, &r), r);
    probe(what, value, vidm_factorize_clip(f, frames, masks, count, &rs), rs);
    vidm_result_free(r);
    vidm_results_free(rs);
}

int main(void) {
    memset(grey, 255, sizeof grey / 2);
    vidm_options o = vidm_options_default();
    o.inpainter = "temporal";
    o.size = 32;
    vidm_factorizer *f = NULL;
    if (vidm_factorizer_new(&o, &f) != VIDM_OK) {
        fprintf(stderr, "vidm_factorizer_new: %s\n", vidm_last_error());
        return 1;
    }
    reset();
    for (size_t i = 0; i < UNSIGNED_COUNT; i++) {
        uint64_t v = UNSIGNED[i];
        uint32_t v32 = v > UINT32_MAX ? UINT32_MAX : (uint32_t)v;
        if (v <= N || v > PTRDIFF_MAX / sizeof(vidm_image)) /* a count past the array is the host's bug */
            factorize(f, "count", (double)v, (size_t)v, 0);
        factorize(f, "target", (double)v, N, (size_t)v);
        frames[1].width = v32, factorize(f, "width", v32, N, 0), reset();
        masks[2].height = v32, factorize(f, "height", v32, N, 0), reset();
        /* A longer stride than the buffer's, with rows still in the address space, is the host's bug. */
        if (v < W * 3 || v > PTRDIFF_MAX / H)
            frames[3].stride_bytes = (size_t)v, factorize(f, "stride_bytes", (double)v, N, 0), reset();
        masks[0].encoding = v32, factorize(f, "encoding", v32, N, 0), reset();

        vidm_results *rs = NULL;
        const vidm_result *got = NULL;
        if (vidm_factorize_clip(f, frames, masks, N, &rs) == VIDM_OK) {
            probe("vidm_results_get index", (double)v, vidm_results_get(rs, (size_t)v, &got), v < N ? NULL : got);
            vidm_results_free(rs);
        }
    }
    for (size_t i = 0; i < DOUBLE_COUNT; i++) {
        vidm_stream *s = NULL;
        probe("vidm_stream_new fps", DOUBLES[i], vidm_stream_new(f, DOUBLES[i], &s), s);
        if (s != NULL) {
            vidm_result *r = NULL;
            for (int k = 0; k < 3; k++) {
                probe("vidm_stream_push", DOUBLES[i], vidm_stream_push(s, &frames[0], &masks[0], &r), r);
                vidm_result_free(r), r = NULL;
            }
            vidm_image huge = {pixels, UINT32_MAX, UINT32_MAX, SIZE_MAX, VIDM_RGB8};
            probe("vidm_stream_push huge frame", DOUBLES[i], vidm_stream_push(s, &huge, &masks[0], &r), r);
            vidm_stream_free(s);
        }
    }
    vidm_factorizer_free(f);
    return probed("the calls");
}
