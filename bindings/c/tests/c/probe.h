/* The hostile probes' one rule (issue 29): whatever a numeric argument holds, a call returns a
 * status, never VIDM_ERR_PANIC and never an abort of its host; a failed call names its problem
 * and leaves its out handle NULL. Each probe program counts the breaches and exits 1 on any. */
#ifndef VIDM_TEST_PROBE_H
#define VIDM_TEST_PROBE_H

#include "vidm.h"

#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

static int breaches = 0;
static int probes = 0;

/* `got` from the call `what` (its argument's value in `value`), whose out handle now is `out`. */
static void probe(const char *what, double value, vidm_status got, const void *out) {
    probes++;
    const char *message = vidm_last_error();
    if (got == VIDM_ERR_PANIC) {
        fprintf(stderr, "%s = %g: VIDM_ERR_PANIC: %s\n", what, value, message);
        breaches++;
    } else if (got != VIDM_OK && (message[0] == '\0' || out != NULL)) {
        fprintf(stderr, "%s = %g: status %d, message \"%s\", out %p\n", what, value, got, message, out);
        breaches++;
    }
}

/* The values every unsigned argument is probed at, and every double. */
static const uint64_t UNSIGNED[] = {0, 1, UINT32_MAX / 2, UINT32_MAX, SIZE_MAX / 2, SIZE_MAX};
#define UNSIGNED_COUNT (sizeof UNSIGNED / sizeof UNSIGNED[0])
static const double DOUBLES[] = {0.0, -0.0, -1.0, DBL_MIN, 1e-300, 1e10, 1e300, DBL_MAX, -DBL_MAX, INFINITY, -INFINITY, NAN};
#define DOUBLE_COUNT (sizeof DOUBLES / sizeof DOUBLES[0])

static int probed(const char *family) {
    if (breaches == 0)
        printf("ok: %d probes of %s\n", probes, family);
    return breaches == 0 ? 0 : 1;
}

#endif
