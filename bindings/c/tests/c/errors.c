/* Bad inputs through the C ABI: each returns its error status, with vidm_last_error() naming the
 * problem, and leaves the out handle NULL. Exit 1 on the first that does not. */
#include "vidm.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

static int failures = 0;

static void expect(const char *what, vidm_status got, vidm_status want, const char *words) {
    const char *message = vidm_last_error();
    if (got != want || strstr(message, words) == NULL) {
        fprintf(stderr, "%s: status %d (want %d), message \"%s\" (want it to contain \"%s\")\n", what, got, want,
                message, words);
        failures++;
    }
}

int main(void) {
    vidm_factorizer *f = NULL;
    vidm_options opts = vidm_options_default();
    opts.steps = 2;

    expect("NULL out", vidm_factorizer_new(&opts, NULL), VIDM_ERR_NULL_POINTER, "out is NULL");
    opts.inpainter = "gan";
    expect("unknown inpainter", vidm_factorizer_new(&opts, &f), VIDM_ERR_INVALID_ARGUMENT, "options.inpainter \"gan\"");
    opts.inpainter = NULL;
    opts.precision = "f8";
    expect("unknown precision", vidm_factorizer_new(&opts, &f), VIDM_ERR_INVALID_ARGUMENT, "options.precision \"f8\"");
    opts.precision = NULL;
    opts.fps = 1e300;
    expect("options.fps", vidm_factorizer_new(&opts, &f), VIDM_ERR_INVALID_ARGUMENT,
           "options.fps = 1e300: must be a finite number in (0, 10000]");
    opts.fps = 30.0;
    opts.weights = "/nonexistent/weights.safetensors";
    expect("missing weights", vidm_factorizer_new(&opts, &f), VIDM_ERR_ENGINE, "/nonexistent/weights.safetensors");
    if (f != NULL) {
        fprintf(stderr, "a failed vidm_factorizer_new left a handle\n");
        failures++;
    }
    opts.weights = NULL;
    opts.segmenter = "/nonexistent/deeplab.pth";
    expect("missing segmenter", vidm_factorizer_new(&opts, &f), VIDM_ERR_ENGINE, "/nonexistent/deeplab.pth");
    opts.segmenter = "../../tests/fixtures/deeplab/resnet101-reduced.pth";
    uint32_t classes[] = {1, 2};
    opts.agent_classes = classes;
    opts.agent_class_count = 2;
    expect("agent class out of range", vidm_factorizer_new(&opts, &f), VIDM_ERR_INVALID_ARGUMENT, "options.agent_classes = 2");
    opts.agent_classes = NULL;
    expect("agent classes NULL", vidm_factorizer_new(&opts, &f), VIDM_ERR_INVALID_ARGUMENT, "options.agent_classes is NULL");
    opts.agent_class_count = 0;
    opts.segmenter = NULL;
    vidm_status s = vidm_factorizer_new(&opts, &f);
    if (s != VIDM_OK) {
        fprintf(stderr, "vidm_factorizer_new: %s\n", vidm_last_error());
        return 1;
    }
    if (strcmp(vidm_last_error(), "") != 0) {
        fprintf(stderr, "the last error was not cleared by a call that succeeded\n");
        failures++;
    }

    enum { W = 40, H = 30, N = 4 };
    static unsigned char pixels[W * H * 3], grey[W * H];
    memset(grey, 255, sizeof grey / 2);
    vidm_image frames[N], masks[N];
    for (int i = 0; i < N; i++) {
        frames[i] = (vidm_image){pixels, W, H, W * 3, VIDM_RGB8};
        masks[i] = (vidm_image){grey, W, H, W, VIDM_MONO8};
    }
    vidm_result *r = NULL;
    vidm_results *rs = NULL;

    expect("NULL factorizer", vidm_factorize(NULL, frames, masks, N, 0, &r), VIDM_ERR_NULL_POINTER, "factorizer is NULL");
    expect("NULL masks", vidm_factorize(f, frames, NULL, N, 0, &r), VIDM_ERR_INVALID_ARGUMENT,
           "no masks and no segmenter: give each frame's mask, or set options.segmenter to segment the frames");
    expect("no frames", vidm_factorize_clip(f, frames, masks, 0, &rs), VIDM_ERR_INVALID_ARGUMENT, "count is 0");
    expect("too few frames", vidm_factorize_clip(f, frames, masks, 2, &rs), VIDM_ERR_INVALID_ARGUMENT, "needs at least 4");
    expect("target past the end", vidm_factorize(f, frames, masks, N, 7, &r), VIDM_ERR_INVALID_ARGUMENT,
           "target frame 7: the clip has 4 frames");

    frames[2].encoding = 9;
    expect("unknown encoding", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE, "frame 2: unknown encoding 9");
    frames[2].encoding = VIDM_RGB8;
    frames[1].stride_bytes = W * 3 - 1;
    expect("short stride", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE,
           "frame 1: stride_bytes 119 is less than a row of 40 RGB8 pixels (120 bytes)");
    frames[1].stride_bytes = W * 3;
    masks[3].data = NULL;
    expect("NULL image data", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE, "mask 3: data is NULL");
    masks[3].data = grey;
    masks[0].width = 0;
    expect("empty image", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE, "mask 0: the image is 0x30");
    masks[0].width = W - 10;
    expect("frame and mask sizes differ", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE,
           "the frame is 40x30 and its mask 30x30");
    masks[0].width = W;
    /* Sizes are checked with checked arithmetic before a pixel is read or a byte allocated. */
    frames[0] = (vidm_image){pixels, 1u << 31, 1u << 31, (size_t)3 << 31, VIDM_RGB8};
    expect("huge image", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE,
           "frame 0: the image is 2147483648x2147483648; each side must be at most 16384 pixels");
    frames[0] = (vidm_image){pixels, W, H, SIZE_MAX / 2, VIDM_RGB8};
    expect("rows past the address space", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_IMAGE,
           "frame 0: 30 rows of stride_bytes");
    frames[0] = (vidm_image){pixels, W, H, W * 3, VIDM_RGB8};
    /* More pixels than the machine's memory holds (each image's data is not read: the total is
     * refused first). */
    enum { MANY = 4096, SIDE = 16384 };
    static vidm_image big[MANY];
    for (int i = 0; i < MANY; i++)
        big[i] = (vidm_image){pixels, SIDE, SIDE, SIDE * 3, VIDM_RGB8};
    expect("more than the memory", vidm_factorize_clip(f, big, big, MANY, &rs), VIDM_ERR_IMAGE,
           "more than the machine's available memory allows");
    if (r != NULL || rs != NULL) {
        fprintf(stderr, "a failed call left a result\n");
        failures++;
    }

    vidm_stream *stream = NULL;
    /* Issue 29: 1e10 once aborted the host (a 1.7 TB ring), 1e300 and DBL_MAX panicked. */
    const double bad_fps[] = {-1.0, 0.0, 1e10, 1e300, DBL_MAX, INFINITY, NAN};
    for (size_t i = 0; i < sizeof bad_fps / sizeof bad_fps[0]; i++) {
        expect("bad fps", vidm_stream_new(f, bad_fps[i], &stream), VIDM_ERR_INVALID_ARGUMENT,
               "must be a finite number in (0, 10000]");
        if (stream != NULL) {
            fprintf(stderr, "a refused fps made a stream\n");
            failures++;
        }
    }
    s = vidm_stream_new(f, 30.0, &stream);
    if (s != VIDM_OK) {
        fprintf(stderr, "vidm_stream_new: %s\n", vidm_last_error());
        return 1;
    }
    expect("factorizer lent to a stream", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_ERR_BUSY, "in use by a stream");
    expect("free while lent", vidm_factorizer_free(f), VIDM_ERR_BUSY, "in use by a stream");
    expect("stream frame size mismatch", vidm_stream_push(stream, &frames[0], &(vidm_image){grey, 20, 20, 20, VIDM_MONO8}, &r),
           VIDM_ERR_IMAGE, "stream frame 0: the frame is 40x30 and its mask 20x20");
    vidm_stream_free(stream);
    expect("factorizer back after the stream", vidm_factorize(f, frames, masks, N, 0, &r), VIDM_OK, "");
    vidm_result_free(r);
    expect("results index", vidm_results_get(NULL, 0, NULL), VIDM_ERR_NULL_POINTER, "out is NULL");
    vidm_factorizer_free(f);
    if (failures == 0)
        printf("ok\n");
    return failures == 0 ? 0 : 1;
}
