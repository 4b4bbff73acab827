/* Baked model: with refinement 1 it is level 2's tetrahedrization A (the spline interpolates
 * the grid, so the fine lattice is the grid); at every refinement it carries the grid's own
 * corrections at the coarse nodes; it approaches level 3 as the lattice gets finer; bad
 * refinements are refused. */
#include <check.h>
#include <stdlib.h>
#include <string.h>

#include "core/tcmath.h"
#include "trackcal/calib.h"

#define H 4.1

static tc_vec3 warp(tc_vec3 p)
{
    return tc_v3(1.0 + p.x + 0.5 * sin(p.y / 6) + 0.03 * p.x * p.z / H, -2 + p.y + 0.4 * cos(p.x / 8),
                 0.5 + p.z + 0.3 * sin((p.x - p.y) / 9) + 0.02 * p.y);
}

static tc_quat qfield(tc_vec3 p)
{
    return tc_q_from_axis_angle(tc_v3(0.3, 1, -0.4), 0.04 * sin(p.x / 7) + 0.03 * cos(p.y / 5));
}

typedef struct {
    int dim[3];
    tc_vec3 c[80], t[80];
    tc_quat q[80];
    tc_grid g;
} synth;

static void synth_init(synth *s)
{
    s->dim[0] = 5, s->dim[1] = 4, s->dim[2] = 3;
    for (int v = 0; v < 60; v++) {
        s->c[v] = tc_v3((v % 5) * H, ((v / 5) % 4) * H, (v / 20) * H);
        s->t[v] = warp(s->c[v]);
        s->q[v] = tc_q_mul(qfield(s->c[v]), tc_q_identity());
    }
    memcpy(s->g.dim, s->dim, sizeof s->dim);
    s->g.correct = s->c;
    s->g.tracked = s->t;
    s->g.q_tracked = s->q;
    s->g.q_correct = tc_q_identity();
}

static tc_calib *build(const synth *s, int bake, int tets)
{
    tc_build_options o;
    tc_build_options_default(&o);
    o.models = TC_MODEL_BIT(TC_MODEL_BAKED);
    o.bake = bake;
    o.tets = tets;
    tc_calib *c = NULL;
    ck_assert_int_eq(tc_calib_build(&s->g, &o, &c, NULL), TC_OK);
    return c;
}

static tc_result run(const tc_calib *c, int model, int level, tc_pose in)
{
    tc_apply_options ao;
    tc_apply_options_default(c, &ao);
    ao.model = model;
    ao.level = level;
    tc_result r;
    ck_assert_int_eq(tc_calib_apply(c, &ao, &in, &r), TC_OK);
    return r;
}

static tc_pose random_in(unsigned *seed, double shrink)
{
    double u[3] = {4, 3, 2};
    for (int a = 0; a < 3; a++)
        u[a] *= shrink * (double)rand_r(seed) / RAND_MAX + (1 - shrink) / 2;
    tc_pose in = {warp(tc_v3(u[0] * H, u[1] * H, u[2] * H)), tc_q_from_axis_angle(tc_v3(1, 2, 3), 0.7)};
    return in;
}

START_TEST(refinement_one_is_level2_A)
{
    synth s;
    synth_init(&s);
    tc_calib *c = build(&s, 1, TC_TETS_A);
    unsigned seed = 1;
    for (int i = 0; i < 300; i++) {
        tc_pose in = random_in(&seed, 1.3); /* also the shell */
        tc_result a = run(c, TC_MODEL_BAKED, 3, in), b = run(c, TC_MODEL_LEVELS, 2, in);
        ck_assert_int_eq(a.region, b.region);
        ck_assert_msg(tc_v3_norm(tc_v3_sub(a.pose.p, b.pose.p)) < 1e-9, "sample %d", i);
        ck_assert(tc_q_angle_between(a.pose.q, b.pose.q) < 1e-9);
    }
    tc_calib_destroy(c);
}
END_TEST

START_TEST(exact_at_coarse_nodes)
{
    synth s;
    synth_init(&s);
    for (int n = 2; n <= 4; n++) {
        tc_calib *c = build(&s, n, TC_TETS_AVERAGE);
        for (int v = 0; v < 60; v++) {
            tc_pose in = {s.t[v], s.q[v]};
            tc_result r = run(c, TC_MODEL_BAKED, 3, in);
            ck_assert_int_eq(r.region, TC_REGION_GRID);
            ck_assert_msg(tc_v3_norm(tc_v3_sub(r.pose.p, s.c[v])) < 1e-9, "n %d node %d: %g", n, v,
                          tc_v3_norm(tc_v3_sub(r.pose.p, s.c[v])));
            ck_assert(tc_q_angle_between(r.pose.q, tc_q_identity()) < 1e-9);
        }
        tc_calib_destroy(c);
    }
}
END_TEST

START_TEST(approaches_level3)
{
    synth s;
    synth_init(&s);
    double dev[3];
    const int ns[3] = {1, 2, 6};
    for (int t = 0; t < 3; t++) {
        tc_calib *c = build(&s, ns[t], TC_TETS_AVERAGE);
        unsigned seed = 4;
        double sum = 0;
        int cnt = 0;
        for (int i = 0; i < 300; i++) {
            tc_pose in = random_in(&seed, 0.9);
            tc_result a = run(c, TC_MODEL_BAKED, 3, in), b = run(c, TC_MODEL_LEVELS, 3, in);
            if (b.level != 3)
                continue;
            sum += tc_v3_norm(tc_v3_sub(a.pose.p, b.pose.p));
            cnt++;
        }
        ck_assert_int_gt(cnt, 250);
        dev[t] = sum / cnt;
        tc_calib_destroy(c);
    }
    /* piecewise-linear interpolation error: O(h^2), so 1 -> 6 cuts it by far more than 6 */
    ck_assert_msg(dev[1] < 0.5 * dev[0] && dev[2] < dev[0] / 6, "%g %g %g", dev[0], dev[1], dev[2]);
}
END_TEST

START_TEST(bad_refinement)
{
    synth s;
    synth_init(&s);
    tc_build_options o;
    tc_build_options_default(&o);
    o.models = TC_MODEL_BIT(TC_MODEL_BAKED);
    o.bake = 17;
    tc_calib *c = NULL;
    ck_assert_int_eq(tc_calib_build(&s.g, &o, &c, NULL), TC_ERR_ARG);
    o.bake = -1;
    ck_assert_int_eq(tc_calib_build(&s.g, &o, &c, NULL), TC_ERR_ARG);
    ck_assert_ptr_null(c);
}
END_TEST

int main(void)
{
    Suite *s = suite_create("bake");
    TCase *tc = tcase_create("bake");
    tcase_set_timeout(tc, 30);
    tcase_add_test(tc, refinement_one_is_level2_A);
    tcase_add_test(tc, exact_at_coarse_nodes);
    tcase_add_test(tc, approaches_level3);
    tcase_add_test(tc, bad_refinement);
    suite_add_tcase(s, tc);
    SRunner *sr = srunner_create(s);
    srunner_run_all(sr, CK_NORMAL);
    int nf = srunner_ntests_failed(sr);
    srunner_free(sr);
    return nf == 0 ? 0 : 1;
}
