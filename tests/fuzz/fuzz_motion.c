/*
 * fuzz_motion — the emulator's keyframe motion files (tcsim_motion_parse) on hostile text.
 *
 * Input: byte 0: nsensors-1 (mod 8) and the seed of the sample times; the rest is the file.
 * A script that parses must give, for every sensor at any time (before the first key,
 * between keys, after the last, far away), a finite position and a unit quaternion;
 * live overrides (set/release) must keep that true.
 */
#include "fuzz_common.h"

#include "core/tcmath.h"
#include "sim/motion.h"

#include <math.h>

static void check_pose(const tcsim_motion *m, int s, double t)
{
    tc_pose p;
    tcsim_motion_pose(m, s, t, &p);
    FUZZ_CHECK(tc_v3_finite(p.p) && tc_q_finite(p.q));
    FUZZ_CHECK(fabs(tc_q_norm(p.q) - 1.0) < 1e-9);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    int nsensors = 1 + (data[0] & 7);
    char *text = fuzz_dup(data + 1, size - 1);
    tcsim_motion_volume vol = {{10, 10, 5}, {8, 8, 4}, {0.92387953251128674, 0, 0, 0.38268343236508978}};
    tcsim_motion *m = NULL;
    char err[256];
    err[0] = 'x';
    int rc = tcsim_motion_parse(text, size - 1, "fuzz.motion", nsensors, &vol, &m, err, sizeof err);
    free(text);
    if (rc != 0) {
        FUZZ_CHECK(rc < 0 && fuzz_terminated(err, sizeof err) && strncmp(err, "fuzz.motion", 11) == 0);
        return 0;
    }
    FUZZ_CHECK(m != NULL);
    fuzz_rng rng;
    fuzz_rng_init(&rng, data, 1);
    static const double fixed[] = {-1e9, -1, 0, 1e-9, 0.5, 1, 2.5, 10, 1e6, 1e300};
    for (int s = 0; s < nsensors; s++) {
        for (size_t i = 0; i < sizeof fixed / sizeof fixed[0]; i++)
            check_pose(m, s, fixed[i]);
        for (int i = 0; i < 8; i++)
            check_pose(m, s, (double)(fuzz_rng_next(&rng) % 100000) * 1e-3);
    }
    tc_pose held = {{1, 2, 3}, {0, 0, 0, 2}};
    FUZZ_CHECK(tcsim_motion_set(m, -1, &held) == 0);
    check_pose(m, 0, 1.0);
    FUZZ_CHECK(tcsim_motion_release(m, nsensors - 1) == 0);
    check_pose(m, nsensors - 1, 1.0);
    tcsim_motion_destroy(m);
    return 0;
}
