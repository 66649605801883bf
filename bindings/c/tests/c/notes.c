/* The library's notes reach the host's callback, never its stderr; options.schedules picks the
 * schedules. argv[1]: "silent" (no callback installed), "callback", "tune" or "bad". A schedule
 * cache the test made corrupt is in $XDG_CACHE_HOME. Prints "ok" or what went wrong. */
#include "vidm.h"

#include <stdio.h>
#include <string.h>

static int notes;

static void on_note(int32_t level, const char *message, void *user) {
    (void)user;
    printf("note %d: %s\n", level, message);
    notes++;
}

int main(int argc, char **argv) {
    const char *mode = argc > 1 ? argv[1] : "silent";
    if (strcmp(mode, "silent") != 0)
        vidm_set_log_callback(on_note, 2, NULL);
    vidm_options opts = vidm_options_default();
    opts.steps = 1;
    if (strcmp(mode, "tune") == 0)
        opts.schedules = "tune:5";
    if (strcmp(mode, "bad") == 0)
        opts.schedules = "fast";
    vidm_factorizer *f = NULL;
    vidm_status s = vidm_factorizer_new(&opts, &f);
    if (strcmp(mode, "bad") == 0) {
        if (s != VIDM_ERR_INVALID_ARGUMENT || strstr(vidm_last_error(), "options.schedules 'fast'") == NULL) {
            printf("schedules \"fast\": status %d, \"%s\"\n", s, vidm_last_error());
            return 1;
        }
        printf("ok\n");
        return 0;
    }
    if (s != VIDM_OK) {
        printf("vidm_factorizer_new: %s\n", vidm_last_error());
        return 1;
    }
    vidm_build build;
    if (vidm_factorizer_build(f, &build) != VIDM_OK || build.total_ms <= 0 || build.warm_up_ms <= 0 ||
        build.warm_up_ms > build.total_ms) {
        printf("build: total %.1f ms, warm-up %.1f ms\n", build.total_ms, build.warm_up_ms);
        return 1;
    }
    if (strcmp(mode, "tune") == 0 && (build.tuned_shapes == 0 || build.tune_s <= 0)) {
        printf("tune: %u shapes in %.2f s\n", build.tuned_shapes, build.tune_s);
        return 1;
    }
    /* The corrupt table is ignored: every default (0), unless this build tuned a table of its own. */
    if ((build.schedule_table != 0) != (strcmp(mode, "tune") == 0)) {
        printf("schedule table %08x after a \"%s\" build\n", build.schedule_table, mode);
        return 1;
    }
    vidm_factorizer_free(f);
    if (strcmp(mode, "callback") == 0 && notes == 0) {
        printf("no note reached the callback\n");
        return 1;
    }
    printf("ok\n");
    return 0;
}
