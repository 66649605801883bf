/* options.seg_size 100000 (the segmenter's resize) is refused with a named error, not an abort of
 * the host: the factorizer is not made, or its first segmentation fails. Prints "ok". */
#include "vidm.h"

#include <stdio.h>
#include <string.h>

int main(void) {
    vidm_options opts = vidm_options_default();
    opts.steps = 2;
    opts.segmenter = "../../tests/fixtures/deeplab/resnet101-reduced.pth";
    opts.seg_size = 100000;
    vidm_factorizer *f = NULL;
    vidm_status s = vidm_factorizer_new(&opts, &f);
    if (s == VIDM_OK) {
        enum { W = 40, H = 30, N = 4 };
        static unsigned char pixels[W * H * 3];
        vidm_image frames[N];
        for (int i = 0; i < N; i++)
            frames[i] = (vidm_image){pixels, W, H, W * 3, VIDM_RGB8};
        vidm_results *rs = NULL;
        s = vidm_factorize_clip(f, frames, NULL, N, &rs);
        vidm_results_free(rs);
        vidm_factorizer_free(f);
    }
    if (s == VIDM_OK || strstr(vidm_last_error(), "100000") == NULL) {
        fprintf(stderr, "seg_size 100000: status %d, message \"%s\" (want an error naming 100000)\n", s, vidm_last_error());
        return 1;
    }
    printf("ok\n");
    return 0;
}
