/* rbf module: exact at the centres, reproduces linear functions (the polynomial term), the
 * plane hold-out shape choice returns the argmin of its scores and does not take the
 * near-cone kernel on smooth data, argument checks. scipy agreement: tests/py/test_models_oracle.py. */
#include <check.h>
#include <stdlib.h>
#include <string.h>

#include "core/rbf.h"
#include "core/tcmath.h"

static double urand(unsigned *s) { return (double)rand_r(s) / RAND_MAX; }

static void scatter(int n, tc_vec3 *p, unsigned *s)
{
    for (int i = 0; i < n; i++)
        p[i] = tc_v3(20 * urand(s), 15 * urand(s), 8 * urand(s));
}

static void smooth_vals(int n, const tc_vec3 *p, double *v)
{
    for (int i = 0; i < n; i++) {
        double *o = v + (size_t)i * TC_RBF_NCOMP;
        o[0] = 0.3 * sin(p[i].x / 6) + 0.01 * p[i].y * p[i].z;
        o[1] = 0.2 * cos(p[i].y / 5) - 0.02 * p[i].x;
        o[2] = 0.1 * sin((p[i].x + p[i].z) / 7);
        o[3] = 1;
        o[4] = 0.01 * p[i].x;
        o[5] = -0.005 * p[i].y;
        o[6] = 0.002 * p[i].z * p[i].x;
    }
}

START_TEST(exact_at_centres)
{
    unsigned seed = 5;
    enum { N = 60 };
    tc_vec3 p[N];
    double v[N * TC_RBF_NCOMP];
    scatter(N, p, &seed);
    smooth_vals(N, p, v);
    for (int k = 0; k < 2; k++) {
        tc_rbf r;
        ck_assert_int_eq(tc_rbf_build(k, N, p, v, k == TC_RBF_MQ ? 1.5 : 0, 3.0, &r), TC_OK);
        for (int i = 0; i < N; i++) {
            double o[TC_RBF_NCOMP];
            tc_rbf_eval(&r, p[i], o);
            for (int c = 0; c < TC_RBF_NCOMP; c++)
                ck_assert_msg(fabs(o[c] - v[i * TC_RBF_NCOMP + c]) < 1e-9, "kernel %d centre %d comp %d: %g vs %g", k,
                              i, c, o[c], v[i * TC_RBF_NCOMP + c]);
        }
        tc_rbf_fini(&r);
    }
}
END_TEST

START_TEST(reproduces_linear)
{
    unsigned seed = 9;
    enum { N = 40 };
    tc_vec3 p[N];
    double v[N * TC_RBF_NCOMP];
    scatter(N, p, &seed);
    for (int i = 0; i < N; i++)
        for (int c = 0; c < TC_RBF_NCOMP; c++)
            v[i * TC_RBF_NCOMP + c] = 0.5 * c - 0.1 * (c + 1) * p[i].x + 0.03 * p[i].y - 0.07 * c * p[i].z;
    for (int k = 0; k < 2; k++) {
        tc_rbf r;
        ck_assert_int_eq(tc_rbf_build(k, N, p, v, k == TC_RBF_MQ ? 0.8 : 0, 2.0, &r), TC_OK);
        for (int t = 0; t < 100; t++) {
            tc_vec3 q = tc_v3(-5 + 30 * urand(&seed), 20 * urand(&seed), 10 * urand(&seed));
            double o[TC_RBF_NCOMP];
            tc_rbf_eval(&r, q, o);
            for (int c = 0; c < TC_RBF_NCOMP; c++) {
                double want = 0.5 * c - 0.1 * (c + 1) * q.x + 0.03 * q.y - 0.07 * c * q.z;
                ck_assert_msg(fabs(o[c] - want) < 1e-8, "kernel %d: %g vs %g", k, o[c], want);
            }
        }
        tc_rbf_fini(&r);
    }
}
END_TEST

START_TEST(shape_choice_on_thin_grid)
{
    int dim[3] = {7, 5, 3};
    enum { N = 105 };
    tc_vec3 p[N];
    double v[N * TC_RBF_NCOMP];
    for (int i = 0; i < N; i++)
        p[i] = tc_v3(4.1 * (i % 7) + 0.05 * sin(i), 4.1 * ((i / 7) % 5), 4.1 * (i / 35) + 0.03 * cos(i));
    smooth_vals(N, p, v);
    const double cand[] = {0.05, 0.5, 1, 2, 4};
    double shape, score, scores[5];
    ck_assert_int_eq(tc_rbf_choose_shape(dim, p, v, 4.1, cand, 5, &shape, &score, scores), TC_OK);
    int best = 0;
    for (int i = 0; i < 5; i++) {
        ck_assert(isfinite(scores[i]) && scores[i] > 0);
        if (scores[i] < scores[best])
            best = i;
    }
    ck_assert(shape == cand[best]);
    ck_assert(score == scores[best]);
    ck_assert_msg(shape > 0.05, "a nearly conical kernel should not win on smooth data (scores %g %g)", scores[0],
                  scores[best]);
    /* A 2x2x2 grid has no interior plane: the middle candidate, score 0. */
    int d2[3] = {2, 2, 2};
    ck_assert_int_eq(tc_rbf_choose_shape(d2, p, v, 4.1, cand, 5, &shape, &score, NULL), TC_OK);
    ck_assert(shape == cand[2] && score == 0);
}
END_TEST

START_TEST(bad_arguments)
{
    tc_vec3 p[4] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    double v[4 * TC_RBF_NCOMP] = {0};
    tc_rbf r;
    ck_assert_int_eq(tc_rbf_build(TC_RBF_MQ, 3, p, v, 1, 1, &r), TC_ERR_ARG);
    ck_assert_int_eq(tc_rbf_build(TC_RBF_MQ, 4, p, v, 0, 1, &r), TC_ERR_ARG);
    ck_assert_int_eq(tc_rbf_build(TC_RBF_TPS, 4, p, v, 0, 0, &r), TC_ERR_ARG);
    ck_assert_int_eq(tc_rbf_build(7, 4, p, v, 1, 1, &r), TC_ERR_ARG);
    ck_assert_int_eq(tc_rbf_build(TC_RBF_TPS, 4, p, NULL, 0, 1, &r), TC_ERR_ARG);
    /* four coplanar centres: the linear term is not determined */
    tc_vec3 flat[4] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}};
    int rc = tc_rbf_build(TC_RBF_TPS, 4, flat, v, 0, 1, &r);
    ck_assert_int_eq(rc, TC_ERR_NUMERIC);
}
END_TEST

int main(void)
{
    Suite *s = suite_create("rbf");
    TCase *tc = tcase_create("rbf");
    tcase_add_test(tc, exact_at_centres);
    tcase_add_test(tc, reproduces_linear);
    tcase_add_test(tc, shape_choice_on_thin_grid);
    tcase_add_test(tc, bad_arguments);
    suite_add_tcase(s, tc);
    SRunner *sr = srunner_create(s);
    srunner_run_all(sr, CK_NORMAL);
    int nf = srunner_ntests_failed(sr);
    srunner_free(sr);
    return nf == 0 ? 0 : 1;
}
