/*
 * fuzz_testfile — test-point files (tc_testfile_parse) on hostile input.
 * On success: finite positions, unit quaternions where present, increasing lines.
 */
#include "fuzz_common.h"

#include "core/tcmath.h"
#include "io/gridfile.h"

#include <math.h>

static int unit(tc_quat q) { return tc_q_finite(q) && fabs(tc_q_norm(q) - 1.0) < 1e-9; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = fuzz_dup(data, size);
    tc_testfile t;
    char err[256];
    err[0] = 'x';
    int rc = tc_testfile_parse(text, size, "fuzz.test", &t, err, sizeof err);
    free(text);
    if (rc != 0) {
        FUZZ_CHECK(rc < 0);
        FUZZ_CHECK(fuzz_terminated(err, sizeof err) && strncmp(err, "fuzz.test", 9) == 0);
        return 0;
    }
    FUZZ_CHECK(t.n >= 0);
    FUZZ_CHECK(fuzz_terminated(t.units, sizeof t.units));
    for (int i = 0; i < t.n; i++) {
        FUZZ_CHECK(tc_v3_finite(t.correct[i].p) && tc_v3_finite(t.tracked[i].p));
        if (t.has_orientation)
            FUZZ_CHECK(unit(t.correct[i].q) && unit(t.tracked[i].q));
        if (i > 0)
            FUZZ_CHECK(t.line[i] > t.line[i - 1]);
    }
    tc_testfile_fini(&t);
    return 0;
}
