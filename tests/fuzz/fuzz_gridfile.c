/*
 * fuzz_gridfile — grid files (tc_gridfile_parse) on hostile input, and what
 * tcal-build does next with a grid that parses.
 *
 * On success: dims within TC_GRID_MAX_DIM, every point finite, quaternions unit,
 * q_correct unit. Small grids (<= 64 points) are also handed to tc_calib_build:
 * it may refuse them with an error code but must not crash, and a calibration it
 * builds must apply to the grid's own tracked points with finite results.
 */
#include "fuzz_common.h"

#include "core/tcmath.h"
#include "io/gridfile.h"

#include <math.h>

static int unit(tc_quat q) { return tc_q_finite(q) && fabs(tc_q_norm(q) - 1.0) < 1e-9; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = fuzz_dup(data, size);
    tc_gridfile g;
    char err[256];
    err[0] = 'x';
    int rc = tc_gridfile_parse(text, size, "fuzz.grid", &g, err, sizeof err);
    free(text);
    if (rc != 0) {
        FUZZ_CHECK(rc < 0);
        FUZZ_CHECK(fuzz_terminated(err, sizeof err) && strncmp(err, "fuzz.grid", 9) == 0);
        return 0;
    }
    const tc_grid *gr = &g.grid;
    long n = 1;
    for (int a = 0; a < 3; a++) {
        FUZZ_CHECK(gr->dim[a] >= 1 && gr->dim[a] <= TC_GRID_MAX_DIM);
        n *= gr->dim[a];
    }
    FUZZ_CHECK(n <= TC_GRID_MAX_POINTS);
    FUZZ_CHECK(fuzz_terminated(g.units, sizeof g.units));
    FUZZ_CHECK(unit(gr->q_correct));
    for (long i = 0; i < n; i++) {
        FUZZ_CHECK(tc_v3_finite(gr->correct[i]) && tc_v3_finite(gr->tracked[i]));
        if (gr->q_tracked)
            FUZZ_CHECK(unit(gr->q_tracked[i]));
    }
    if (n <= 64) {
        tc_build_options opt;
        tc_build_options_default(&opt);
        tc_calib *c = NULL;
        tc_build_report rep;
        rc = tc_calib_build(gr, &opt, &c, &rep);
        if (rc == TC_OK) {
            FUZZ_CHECK(c != NULL);
            for (long i = 0; i < n; i++) {
                tc_pose in = {gr->tracked[i], gr->q_tracked ? gr->q_tracked[i] : gr->q_correct};
                tc_result res;
                FUZZ_CHECK(tc_calib_apply(c, NULL, &in, &res) == TC_OK);
                FUZZ_CHECK(tc_v3_finite(res.pose.p) && tc_q_finite(res.pose.q));
            }
            tc_calib_destroy(c);
        } else {
            FUZZ_CHECK(rc < 0 && c == NULL);
        }
    }
    tc_gridfile_fini(&g);
    return 0;
}
