/*
 * fuzz_blob — the calibration blob loader (tc_calib_load) on hostile files.
 *
 * A blob that loads must be usable: tc_calib_apply at every level (both level-3
 * solvers) on a few poses returns TC_OK with a finite position and a unit
 * quaternion, and save -> load -> save reproduces the same bytes and id.
 * A blob that does not load must say why in err.
 *
 * The input is loaded twice: as it is (the checksum and length checks themselves),
 * and with its total-length field and CRC-32 trailer fixed up, so that mutations
 * reach the section parsers behind the checksum.
 */
#include "fuzz_common.h"

#include "core/tcmath.h"
#include "trackcal/calib.h"

#include <math.h>

static void check_apply(const tc_calib *c)
{
    double R[9];
    tc_vec3 t;
    tc_quat qR;
    tc_calib_rigid(c, R, &t, &qR);
    int dim[3];
    tc_calib_dims(c, dim);
    FUZZ_CHECK(dim[0] >= 0 && dim[1] >= 0 && dim[2] >= 0);
    FUZZ_CHECK(tc_calib_options(c) != NULL);

    /* Probes given in the user frame near the origin (where tcal-sim grids sit),
     * taken back through the level-1 transform: tracked = R^T (p - t). */
    static const double probe[][3] = {{0, 0, 0}, {3.7, 2.1, 1.3}, {6, 6, 3}, {1e3, -1e3, 5},
                                      {-0.5, 8.2, 0.4}};
    static const tc_quat qs[2] = {{1, 0, 0, 0}, {0.5, 0.5, -0.5, 0.5}};
    for (size_t i = 0; i < sizeof probe / sizeof probe[0]; i++) {
        tc_vec3 d = {probe[i][0] - t.x, probe[i][1] - t.y, probe[i][2] - t.z};
        tc_pose in;
        in.p.x = R[0] * d.x + R[3] * d.y + R[6] * d.z;
        in.p.y = R[1] * d.x + R[4] * d.y + R[7] * d.z;
        in.p.z = R[2] * d.x + R[5] * d.y + R[8] * d.z;
        if (!tc_v3_finite(in.p))
            in.p = (tc_vec3){probe[i][0], probe[i][1], probe[i][2]};
        in.q = qs[i & 1];
        for (int level = 0; level <= 3; level++) {
            for (int solver = 0; solver < (level == 3 ? 2 : 1); solver++) {
                tc_apply_options opt;
                tc_apply_options_default(c, &opt);
                opt.level = level;
                if (level == 3)
                    opt.solver = solver;
                tc_result res;
                int rc = tc_calib_apply(c, &opt, &in, &res);
                FUZZ_CHECK(rc == TC_OK);
                FUZZ_CHECK(res.level <= level);
                FUZZ_CHECK(tc_v3_finite(res.pose.p));
                FUZZ_CHECK(tc_q_finite(res.pose.q));
                FUZZ_CHECK(fabs(tc_q_norm(res.pose.q) - 1.0) < 1e-6);
                FUZZ_CHECK(res.region <= TC_REGION_OUTSIDE);
            }
        }
    }
}

/* CRC-32 IEEE (zlib's crc32), bit by bit: an implementation independent of blob.c's. */
static uint32_t crc32_bitwise(const uint8_t *p, size_t n)
{
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int k = 0; k < 8; k++)
            crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static void load_one(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    load_one(data, size);
    if (size >= 28) {
        uint8_t *fixed = (uint8_t *)fuzz_dup(data, size);
        for (int i = 0; i < 8; i++)
            fixed[16 + i] = (uint8_t)((uint64_t)size >> (8 * i));
        uint32_t crc = crc32_bitwise(fixed, size - 4);
        for (int i = 0; i < 4; i++)
            fixed[size - 4 + i] = (uint8_t)(crc >> (8 * i));
        load_one(fixed, size);
        free(fixed);
    }
    return 0;
}

static void load_one(const uint8_t *data, size_t size)
{
    uint8_t *buf = (uint8_t *)fuzz_dup(data, size);
    tc_calib *c = NULL;
    tc_provenance prov;
    char err[256];
    err[0] = 'x';
    int rc = tc_calib_load(buf, size, &c, &prov, err, sizeof err);
    free(buf);
    if (rc != TC_OK) {
        FUZZ_CHECK(rc < 0);
        FUZZ_CHECK(c == NULL);
        FUZZ_CHECK(fuzz_terminated(err, sizeof err) && err[0] != '\0');
        FUZZ_CHECK(tc_strerror(rc) != NULL);
        return;
    }
    FUZZ_CHECK(c != NULL);
    check_apply(c);

    uint8_t *b1 = NULL, *b2 = NULL;
    size_t n1 = 0, n2 = 0;
    FUZZ_CHECK(tc_calib_save(c, &prov, &b1, &n1) == TC_OK);
    tc_calib *c2 = NULL;
    tc_provenance prov2;
    rc = tc_calib_load(b1, n1, &c2, &prov2, err, sizeof err);
    if (rc != TC_OK)
        fprintf(stderr, "re-load of a re-saved blob failed: %s\n", err);
    FUZZ_CHECK(rc == TC_OK);
    FUZZ_CHECK(tc_calib_save(c2, &prov2, &b2, &n2) == TC_OK);
    FUZZ_CHECK(n1 == n2 && memcmp(b1, b2, n1) == 0);
    /* A canonical input blob is its own re-save: same bytes, same id. */
    if (n1 == size && memcmp(b1, data, size) == 0)
        FUZZ_CHECK(tc_calib_id(c2) == tc_calib_id(c));
    free(b1);
    free(b2);
    tc_calib_destroy(c2);
    tc_calib_destroy(c);
}
