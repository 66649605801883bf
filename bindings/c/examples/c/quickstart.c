#include "vidm.h"
#include <stdio.h>
#include <string.h>

#define W 48
#define H 40
#define N 4

int main(void) {
    static unsigned char frames[N][H][W][3], masks[N][H][W];
    vidm_image frame_images[N], mask_images[N];
    for (int i = 0; i < N; i++) { /* a grey square (the agent, masked) moving across a gradient */
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                int agent = x >= 8 + 8 * i && x < 20 + 8 * i && y >= 12 && y < 28;
                memset(frames[i][y][x], agent ? 128 : x * 5, 3);
                masks[i][y][x] = agent ? 255 : 0;
            }
        frame_images[i] = (vidm_image){&frames[i][0][0][0], W, H, W * 3, VIDM_RGB8};
        mask_images[i] = (vidm_image){&masks[i][0][0], W, H, W, VIDM_MONO8};
    }
    vidm_options options = vidm_options_default(); /* weights NULL: the bundled tiny model */
    options.steps = 10;
    vidm_factorizer *f = NULL;
    vidm_result *r = NULL;
    const uint8_t *env = NULL;
    size_t len = 0;
    unsigned char has = 0;
    uint32_t x = 0, y = 0;
    if (vidm_factorizer_new(&options, &f) != VIDM_OK ||
        vidm_factorize(f, frame_images, mask_images, N, N - 1, &r) != VIDM_OK ||
        vidm_result_env(r, &env, &len) != VIDM_OK || vidm_result_point(r, &has, &x, &y) != VIDM_OK) {
        fprintf(stderr, "vidm: %s\n", vidm_last_error());
        return 1;
    }
    printf("env: %zu bytes; agent top: %s (%u, %u)\n", len, has ? "at" : "none", x, y);
    vidm_result_free(r);
    vidm_factorizer_free(f);
    return 0;
}
