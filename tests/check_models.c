/* Extra correction models (tc_apply_options.model) on a synthetic warped grid with known
 * truth: exact models (rbf-mq, rbf-tps, curvgrid, baked) reproduce the correct pose at every
 * grid point; the LUT equals the level-3 model at its own lattice points; every model
 * survives a blob round trip bit for bit; the default stays the paper's levels until a model
 * is selected, and the selection is stored; models not built are refused; the polynomial
 * caps its powers per axis; no model allocates per sample (counting malloc). */
#include <check.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "core/calib_internal.h"
#include "core/tcmath.h"
#include "trackcal/calib.h"

#define H 4.1

/* ---- allocation counting (glibc): tc_calib_apply must not allocate, whatever the model ---- */
#if defined(__GLIBC__) && !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
#define COUNT_ALLOCS 1
extern void *__libc_malloc(size_t n);
extern void *__libc_calloc(size_t n, size_t m);
extern void *__libc_realloc(void *p, size_t n);
static volatile int counting;
static volatile long nallocs;
void *malloc(size_t n)
{
    if (counting)
        nallocs++;
    return __libc_malloc(n);
}
void *calloc(size_t n, size_t m)
{
    if (counting)
        nallocs++;
    return __libc_calloc(n, m);
}
void *realloc(void *p, size_t n)
{
    if (counting)
        nallocs++;
    return __libc_realloc(p, n);
}
#endif

static const int exact_models[] = {TC_MODEL_RBF_MQ, TC_MODEL_RBF_TPS, TC_MODEL_CURVGRID, TC_MODEL_BAKED};

typedef struct {
    int dim[3];
    tc_vec3 *correct, *tracked;
    tc_quat *q;
    tc_grid g;
} synth;

/* Smooth warp + rotation/translation + orientation error varying with position. */
static tc_vec3 warp(tc_vec3 p)
{
    tc_vec3 w = tc_v3(p.x + 0.4 * sin(p.y / 7) + 0.02 * p.x * p.z / H, p.y + 0.3 * cos(p.x / 9) - 0.01 * p.z * p.z / H,
                      p.z + 0.25 * sin((p.x + p.y) / 11));
    tc_quat r = tc_q_from_axis_angle(tc_v3(0.2, -0.3, 0.93), 0.35);
    return tc_v3_add(tc_q_rotate(r, w), tc_v3(2.0, -1.5, 0.7));
}

static void synth_init(synth *s, int l, int m, int n)
{
    memset(s, 0, sizeof *s);
    s->dim[0] = l, s->dim[1] = m, s->dim[2] = n;
    int np = l * m * n;
    s->correct = calloc((size_t)np, sizeof *s->correct);
    s->tracked = calloc((size_t)np, sizeof *s->tracked);
    s->q = calloc((size_t)np, sizeof *s->q);
    tc_quat qc = tc_q_normalize(tc_q(0.9, 0.1, 0.2, 0.38));
    for (int v = 0; v < np; v++) {
        int i = v % l, j = (v / l) % m, k = v / (l * m);
        s->correct[v] = tc_v3(i * H, j * H, k * H);
        s->tracked[v] = warp(s->correct[v]);
        tc_quat e = tc_q_from_axis_angle(tc_v3(1, 0.5, -0.2), 0.03 * sin(i * 0.7) + 0.02 * j - 0.01 * k);
        s->q[v] = tc_q_normalize(tc_q_mul(tc_q_from_axis_angle(tc_v3(0.2, -0.3, 0.93), 0.35), tc_q_mul(e, qc)));
    }
    memcpy(s->g.dim, s->dim, sizeof s->dim);
    s->g.correct = s->correct;
    s->g.tracked = s->tracked;
    s->g.q_tracked = s->q;
    s->g.q_correct = qc;
}

static void synth_fini(synth *s)
{
    free(s->correct);
    free(s->tracked);
    free(s->q);
}

static tc_calib *build_all(const synth *s, int bake)
{
    tc_build_options o;
    tc_build_options_default(&o);
    o.models = TC_MODELS_ALL;
    o.bake = bake;
    tc_calib *c = NULL;
    ck_assert_int_eq(tc_calib_build(&s->g, &o, &c, NULL), TC_OK);
    return c;
}

static tc_result apply(const tc_calib *c, int model, int level, tc_pose in)
{
    tc_apply_options ao;
    tc_apply_options_default(c, &ao);
    ao.model = model;
    ao.level = level;
    tc_result r;
    ck_assert_int_eq(tc_calib_apply(c, &ao, &in, &r), TC_OK);
    return r;
}

START_TEST(exact_at_grid_points)
{
    synth s;
    synth_init(&s, 6, 5, 3);
    tc_calib *c = build_all(&s, 3);
    ck_assert_uint_eq(tc_calib_models(c), TC_MODELS_ALL);
    for (size_t e = 0; e < sizeof exact_models / sizeof exact_models[0]; e++) {
        double worst_p = 0, worst_q = 0;
        for (int v = 0; v < 6 * 5 * 3; v++) {
            tc_pose in = {s.tracked[v], s.q[v]};
            tc_result r = apply(c, exact_models[e], 3, in);
            ck_assert_int_eq(r.level, 3);
            worst_p = fmax(worst_p, tc_v3_norm(tc_v3_sub(r.pose.p, s.correct[v])));
            worst_q = fmax(worst_q, tc_q_angle_between(r.pose.q, s.g.q_correct));
        }
        ck_assert_msg(worst_p < 1e-9 && worst_q < 1e-9, "%s: worst %g in, %g rad at the grid points",
                      tc_model_name(exact_models[e]), worst_p, worst_q);
    }
    tc_calib_destroy(c);
    synth_fini(&s);
}
END_TEST

/* The LUT is the level-3 (or level-2 fallback) model sampled at its lattice points. */
START_TEST(lut_matches_levels_at_lattice)
{
    synth s;
    synth_init(&s, 6, 5, 3);
    tc_calib *c = build_all(&s, 2);
    const tc_lut *l = &c->lut;
    ck_assert_int_eq(l->dim[0], 11);
    ck_assert_int_eq(l->dim[2], 5);
    int checked = 0;
    double R[9], Rt[9];
    tc_vec3 t;
    tc_calib_rigid(c, R, &t, NULL);
    tc_m3_transpose(R, Rt);
    for (int k = 0; k < l->dim[2]; k++)
        for (int j = 0; j < l->dim[1]; j++)
            for (int i = 0; i < l->dim[0]; i++) {
                tc_vec3 p1 = tc_lut_point(l, i, j, k);
                /* the raw tracked position whose level-1 image is p1 */
                tc_pose in = {tc_m3_apply(Rt, tc_v3_sub(p1, t)), tc_q_identity()};
                tc_result a = apply(c, TC_MODEL_LEVELS, 3, in);
                if (a.region != TC_REGION_GRID || a.level != 3)
                    continue;
                tc_result b = apply(c, TC_MODEL_LUT, 3, in);
                if (b.level != 3)
                    continue;
                ck_assert_msg(tc_v3_norm(tc_v3_sub(a.pose.p, b.pose.p)) < 1e-9, "lattice (%d,%d,%d)", i, j, k);
                checked++;
            }
    ck_assert_int_gt(checked, 50);
    tc_calib_destroy(c);
    synth_fini(&s);
}
END_TEST

static tc_pose random_pose(const synth *s, unsigned *seed)
{
    double u[3];
    for (int a = 0; a < 3; a++)
        u[a] = (double)rand_r(seed) / RAND_MAX * (s->dim[a] - 1);
    tc_vec3 p = warp(tc_v3(u[0] * H, u[1] * H, u[2] * H));
    tc_quat q = tc_q_normalize(tc_q((double)rand_r(seed) / RAND_MAX - 0.5, (double)rand_r(seed) / RAND_MAX - 0.5,
                                    (double)rand_r(seed) / RAND_MAX - 0.5, (double)rand_r(seed) / RAND_MAX - 0.5));
    tc_pose in = {p, q};
    return in;
}

START_TEST(blob_round_trip_every_model)
{
    synth s;
    synth_init(&s, 5, 4, 3);
    tc_calib *c = build_all(&s, 2);
    ck_assert_int_eq(tc_calib_select_model(c, TC_MODEL_RBF_TPS, "because the test says so"), TC_OK);
    uint8_t *buf;
    size_t len;
    ck_assert_int_eq(tc_calib_save(c, NULL, &buf, &len), TC_OK);
    tc_calib *d = NULL;
    char err[256];
    ck_assert_int_eq(tc_calib_load(buf, len, &d, NULL, err, sizeof err), TC_OK);
    ck_assert_uint_eq(tc_calib_models(d), TC_MODELS_ALL);
    ck_assert_int_eq(tc_calib_default_model(d), TC_MODEL_RBF_TPS);
    ck_assert_str_eq(tc_calib_select_reason(d), "because the test says so");
    tc_model_info a, b;
    tc_calib_model_info(c, &a);
    tc_calib_model_info(d, &b);
    ck_assert(a.rbf_shape == b.rbf_shape && a.poly_terms == b.poly_terms && a.bake_tets == b.bake_tets);
    unsigned seed = 7;
    for (int i = 0; i < 200; i++) {
        tc_pose in = random_pose(&s, &seed);
        for (int m = TC_MODEL_DEFAULT; m < TC_MODEL_COUNT; m++) {
            tc_result r1 = apply(c, m, 3, in), r2 = apply(d, m, 3, in);
            ck_assert_msg(memcmp(&r1.pose, &r2.pose, sizeof r1.pose) == 0 && r1.level == r2.level &&
                              r1.flags == r2.flags,
                          "model %s differs after the round trip", tc_model_name(m));
        }
    }
    /* The selected default is what a zeroed options struct gets. */
    tc_pose in = random_pose(&s, &seed);
    tc_apply_options z;
    memset(&z, 0, sizeof z);
    z.level = 3;
    tc_result rz, rt = apply(d, TC_MODEL_RBF_TPS, 3, in);
    ck_assert_int_eq(tc_calib_apply(d, &z, &in, &rz), TC_OK);
    ck_assert(memcmp(&rz.pose, &rt.pose, sizeof rz.pose) == 0);
    /* A truncated model section is refused (the CRC would catch it first, so cut the file). */
    tc_calib *e = NULL;
    ck_assert_int_ne(tc_calib_load(buf, len - 9, &e, NULL, err, sizeof err), TC_OK);
    ck_assert_ptr_null(e);
    free(buf);
    tc_calib_destroy(c);
    tc_calib_destroy(d);
    synth_fini(&s);
}
END_TEST

/* Without a selection, a zeroed options struct is the paper's levels, bit for bit the same as
 * a calibration built without extra models. */
START_TEST(default_is_levels)
{
    synth s;
    synth_init(&s, 5, 4, 3);
    tc_calib *c = build_all(&s, 2), *plain = NULL;
    ck_assert_int_eq(tc_calib_build(&s.g, NULL, &plain, NULL), TC_OK);
    ck_assert_int_eq(tc_calib_default_model(c), TC_MODEL_LEVELS);
    ck_assert_uint_eq(tc_calib_models(plain), TC_MODEL_BIT(TC_MODEL_LEVELS));
    unsigned seed = 3;
    for (int i = 0; i < 100; i++) {
        tc_pose in = random_pose(&s, &seed);
        for (int level = 0; level <= 3; level++) {
            tc_apply_options z;
            memset(&z, 0, sizeof z);
            z.level = level;
            tc_result a, b;
            ck_assert_int_eq(tc_calib_apply(c, &z, &in, &a), TC_OK);
            ck_assert_int_eq(tc_calib_apply(plain, &z, &in, &b), TC_OK);
            ck_assert(memcmp(&a, &b, sizeof a) == 0);
        }
    }
    /* Models that are not there, or out of range, are refused. */
    tc_apply_options ao;
    tc_apply_options_default(plain, &ao);
    tc_pose in = random_pose(&s, &seed);
    tc_result r;
    ao.model = TC_MODEL_RBF_MQ;
    ck_assert_int_eq(tc_calib_apply(plain, &ao, &in, &r), TC_ERR_ARG);
    ao.model = TC_MODEL_COUNT;
    ck_assert_int_eq(tc_calib_apply(c, &ao, &in, &r), TC_ERR_ARG);
    ao.model = -1;
    ck_assert_int_eq(tc_calib_apply(c, &ao, &in, &r), TC_ERR_ARG);
    ck_assert_int_eq(tc_calib_select_model(plain, TC_MODEL_BAKED, NULL), TC_ERR_ARG);
    ck_assert_int_eq(tc_calib_select_model(c, TC_MODEL_DEFAULT, NULL), TC_ERR_ARG);
    ck_assert_int_eq(tc_model_parse("rbf-mq"), TC_MODEL_RBF_MQ);
    ck_assert_int_eq(tc_model_parse("rbf"), -1);
    ck_assert_str_eq(tc_model_name(TC_MODEL_CURVGRID), "curvgrid");
    tc_calib_destroy(c);
    tc_calib_destroy(plain);
    synth_fini(&s);
}
END_TEST

START_TEST(level_two_and_one_under_models)
{
    /* level 1 means level 1 whatever the model; outside the shell every model is level 1. */
    synth s;
    synth_init(&s, 5, 4, 3);
    tc_calib *c = build_all(&s, 2);
    unsigned seed = 11;
    tc_pose far = {tc_v3(500, -400, 300), tc_q_identity()};
    for (int m = TC_MODEL_LEVELS; m < TC_MODEL_COUNT; m++) {
        tc_pose in = random_pose(&s, &seed);
        tc_result a = apply(c, m, 1, in), b = apply(c, TC_MODEL_LEVELS, 1, in);
        ck_assert(memcmp(&a, &b, sizeof a) == 0);
        tc_result o = apply(c, m, 3, far), o1 = apply(c, TC_MODEL_LEVELS, 1, far);
        ck_assert_int_eq(o.region, TC_REGION_OUTSIDE);
        ck_assert(memcmp(&o.pose, &o1.pose, sizeof o.pose) == 0);
    }
    tc_calib_destroy(c);
    synth_fini(&s);
}
END_TEST

START_TEST(poly_caps_powers)
{
    synth s;
    synth_init(&s, 6, 5, 3);
    tc_build_options o;
    tc_build_options_default(&o);
    o.models = TC_MODEL_BIT(TC_MODEL_POLY);
    o.poly_degree = 4;
    tc_calib *c = NULL;
    ck_assert_int_eq(tc_calib_build(&s.g, &o, &c, NULL), TC_OK);
    int maxz = 0, n = 0;
    for (int t = 0; t < c->poly.nterms; t++) {
        maxz = c->poly.exps[t][2] > maxz ? c->poly.exps[t][2] : maxz;
        ck_assert_int_le(c->poly.exps[t][0] + c->poly.exps[t][1] + c->poly.exps[t][2], 4);
        n++;
    }
    ck_assert_int_eq(maxz, 2); /* 3 layers: at most quadratic in z */
    /* monomials a+b+c <= 4: 35; minus c = 3 (a+b <= 1: 3 of them) and c = 4 (1) */
    ck_assert_int_eq(n, 35 - 3 - 1);
    o.poly_degree = 5;
    tc_calib *bad = NULL;
    ck_assert_int_eq(tc_calib_build(&s.g, &o, &bad, NULL), TC_ERR_ARG);
    o.poly_degree = 3;
    o.models = 1u << 12;
    ck_assert_int_eq(tc_calib_build(&s.g, &o, &bad, NULL), TC_ERR_ARG);
    tc_calib_destroy(c);
    synth_fini(&s);
}
END_TEST

START_TEST(no_allocation_per_sample)
{
#ifdef COUNT_ALLOCS
    synth s;
    synth_init(&s, 5, 4, 3);
    tc_calib *c = build_all(&s, 2);
    unsigned seed = 5;
    tc_pose in[64];
    for (int i = 0; i < 64; i++)
        in[i] = random_pose(&s, &seed);
    in[0].p = tc_v3(900, 0, 0); /* outside too */
    tc_apply_options ao;
    tc_apply_options_default(c, &ao);
    long before = nallocs;
    counting = 1;
    double acc = 0;
    for (int m = TC_MODEL_LEVELS; m < TC_MODEL_COUNT; m++) {
        ao.model = m;
        for (int i = 0; i < 64; i++) {
            tc_result r;
            tc_calib_apply(c, &ao, &in[i], &r);
            acc += r.pose.p.x;
        }
    }
    counting = 0;
    ck_assert(isfinite(acc));
    ck_assert_int_eq(nallocs - before, 0);
    tc_calib_destroy(c);
    synth_fini(&s);
#endif
}
END_TEST

/* CRC-32 (IEEE), bitwise: independent of the blob writer's table. */
static uint32_t crc32_bitwise(const uint8_t *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int k = 0; k < 8; k++)
            c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    }
    return c ^ 0xFFFFFFFFu;
}

/* Hostile model sections: mutated bytes past the level sections, CRC fixed up so the
 * parser itself is exercised. Every load must fail cleanly or give a calibration that
 * applies without crashing. */
START_TEST(mutated_model_sections)
{
    synth s;
    synth_init(&s, 4, 3, 3);
    tc_calib *c = build_all(&s, 2);
    tc_calib_select_model(c, TC_MODEL_LUT, "x");
    uint8_t *buf;
    size_t len;
    ck_assert_int_eq(tc_calib_save(c, NULL, &buf, &len), TC_OK);
    /* the first model section (MOPT) starts after REPT; find its tag */
    size_t start = 0;
    for (size_t i = 24; i + 4 < len; i++)
        if (memcmp(buf + i, "MOPT", 4) == 0) {
            start = i;
            break;
        }
    ck_assert_uint_gt(start, 0);
    uint8_t *m = malloc(len);
    unsigned seed = 99;
    int loaded = 0, refused = 0;
    for (int t = 0; t < 300; t++) {
        memcpy(m, buf, len);
        int nflip = 1 + rand_r(&seed) % 4;
        for (int f = 0; f < nflip; f++) {
            size_t at = start + (size_t)rand_r(&seed) % (len - 4 - start);
            /* mostly the section headers and small fields, sometimes anywhere */
            if (rand_r(&seed) % 2)
                at = start + (size_t)rand_r(&seed) % 64;
            m[at] = (uint8_t)rand_r(&seed);
        }
        uint32_t crc = crc32_bitwise(m, len - 4);
        for (int i = 0; i < 4; i++)
            m[len - 4 + i] = (uint8_t)(crc >> (8 * i));
        tc_calib *d = NULL;
        char err[256];
        if (tc_calib_load(m, len, &d, NULL, err, sizeof err) != TC_OK) {
            ck_assert_ptr_null(d);
            ck_assert(err[0] != 0);
            refused++;
            continue;
        }
        loaded++;
        for (int md = TC_MODEL_DEFAULT; md < TC_MODEL_COUNT; md++) {
            if (md && !(tc_calib_models(d) & TC_MODEL_BIT(md)))
                continue;
            tc_pose in = {s.tracked[t % 36], s.q[t % 36]};
            tc_apply_options ao;
            tc_apply_options_default(d, &ao);
            ao.model = md;
            tc_result r;
            ck_assert_int_eq(tc_calib_apply(d, &ao, &in, &r), TC_OK);
        }
        tc_calib_destroy(d);
    }
    ck_assert_int_gt(refused, 50);
    free(m);
    free(buf);
    tc_calib_destroy(c);
    synth_fini(&s);
}
END_TEST

/* Edge grids: 2x2x2 (no interior plane for the shape choice, one cell) and position only. */
START_TEST(small_and_position_only_grids)
{
    synth s;
    synth_init(&s, 2, 2, 2);
    tc_calib *c = build_all(&s, 2);
    ck_assert_uint_eq(tc_calib_models(c), TC_MODELS_ALL);
    for (size_t e = 0; e < sizeof exact_models / sizeof exact_models[0]; e++)
        for (int v = 0; v < 8; v++) {
            tc_pose in = {s.tracked[v], s.q[v]};
            tc_result r = apply(c, exact_models[e], 3, in);
            ck_assert_msg(tc_v3_norm(tc_v3_sub(r.pose.p, s.correct[v])) < 1e-9, "%s node %d",
                          tc_model_name(exact_models[e]), v);
        }
    tc_calib_destroy(c);
    synth_fini(&s);

    synth_init(&s, 5, 4, 3);
    s.g.q_tracked = NULL;
    c = build_all(&s, 2);
    for (int m = TC_MODEL_LEVELS; m < TC_MODEL_COUNT; m++)
        for (int v = 0; v < 60; v += 7) {
            tc_pose in = {s.tracked[v], tc_q_normalize(tc_q(0.3, 0.5, -0.1, 0.8))};
            tc_result r = apply(c, m, 3, in), r1 = apply(c, m, 1, in);
            ck_assert(r.flags & TC_FLAG_NO_ORIENTATION);
            /* no orientation data: q is level 1's, untouched by the model */
            ck_assert(memcmp(&r.pose.q, &r1.pose.q, sizeof r.pose.q) == 0);
        }
    tc_calib_destroy(c);
    synth_fini(&s);
}
END_TEST

int main(void)
{
    Suite *s = suite_create("models");
    TCase *tc = tcase_create("models");
    tcase_set_timeout(tc, 30);
    tcase_add_test(tc, exact_at_grid_points);
    tcase_add_test(tc, lut_matches_levels_at_lattice);
    tcase_add_test(tc, blob_round_trip_every_model);
    tcase_add_test(tc, default_is_levels);
    tcase_add_test(tc, level_two_and_one_under_models);
    tcase_add_test(tc, poly_caps_powers);
    tcase_add_test(tc, no_allocation_per_sample);
    tcase_add_test(tc, small_and_position_only_grids);
    tcase_add_test(tc, mutated_model_sections);
    suite_add_tcase(s, tc);
    SRunner *sr = srunner_create(s);
    srunner_run_all(sr, CK_NORMAL);
    int nf = srunner_ntests_failed(sr);
    srunner_free(sr);
    return nf == 0 ? 0 : 1;
}
