/* check_simplex — bounded downhill simplex: known minima found, bounds never left, the
 * step cap honoured, bad arguments refused. */
#include "core/simplex.h"
#include "trackcal/calib.h"

#include <check.h>
#include <math.h>
#include <stdlib.h>

typedef struct {
    int n;
    double center[TC_SIMPLEX_MAX_DIM];
    double weight[TC_SIMPLEX_MAX_DIM];
    const double *lo, *hi;   /* to count calls outside the box */
    int calls, outside;
} quad_ctx;

static double quad(const double *x, void *vctx)
{
    quad_ctx *q = vctx;
    q->calls++;
    double f = 0;
    for (int d = 0; d < q->n; d++) {
        if ((q->lo && x[d] < q->lo[d]) || (q->hi && x[d] > q->hi[d]))
            q->outside++;
        double e = x[d] - q->center[d];
        f += q->weight[d] * e * e;
    }
    return f;
}

static double rosenbrock(const double *x, void *ctx)
{
    (void)ctx;
    double a = 1 - x[0], b = x[1] - x[0] * x[0];
    return a * a + 100 * b * b;
}

static double urand(unsigned *s)
{
    *s = *s * 1664525u + 1013904223u;
    return (*s >> 8) / 16777216.0;
}

START_TEST(test_quadratic_all_dims)
{
    unsigned seed = 12345;
    for (int n = 1; n <= TC_SIMPLEX_MAX_DIM; n++) {
        quad_ctx q = {.n = n};
        double x[TC_SIMPLEX_MAX_DIM], step[TC_SIMPLEX_MAX_DIM];
        for (int d = 0; d < n; d++) {
            q.center[d] = 10 * urand(&seed) - 5;
            q.weight[d] = 0.5 + 3 * urand(&seed);
            x[d] = 0;
            step[d] = 1;
        }
        int steps = -1;
        double fmin = -1;
        int rc = tc_simplex_minimize(n, quad, &q, x, step, NULL, NULL, 5000, 1e-20, 1e-9,
                                     &steps, &fmin);
        ck_assert_int_eq(rc, 1);
        ck_assert_int_gt(steps, 0);
        ck_assert_int_le(steps, 5000);
        for (int d = 0; d < n; d++)
            ck_assert_double_eq_tol(x[d], q.center[d], 1e-7);
        ck_assert(fmin >= 0 && fmin < 1e-14);
        /* fmin is f at the returned x */
        int calls = q.calls;
        ck_assert_double_eq_tol(quad(x, &q), fmin, 1e-300);
        ck_assert_int_eq(q.calls, calls + 1);
    }
}
END_TEST

START_TEST(test_rosenbrock)
{
    double x[2] = {-1.2, 1.0}, step[2] = {0.5, 0.5};
    int steps;
    double fmin;
    int rc = tc_simplex_minimize(2, rosenbrock, NULL, x, step, NULL, NULL, 5000, 1e-24, 1e-10,
                                 &steps, &fmin);
    ck_assert_int_eq(rc, 1);
    ck_assert_double_eq_tol(x[0], 1.0, 1e-6);
    ck_assert_double_eq_tol(x[1], 1.0, 1e-6);
    ck_assert(fmin < 1e-12);
}
END_TEST

START_TEST(test_bounds_respected)
{
    /* Minimum outside the box in two coordinates: the answer lies on those faces and f is
     * never evaluated outside. The start sits on a bound with the step pointing out. */
    double lo[3] = {-1, -1, -1}, hi[3] = {1, 1, 1};
    quad_ctx q = {.n = 3, .center = {3, -0.25, -7}, .weight = {1, 2, 1}, .lo = lo, .hi = hi};
    double x[3] = {1, 0, 5 /* outside: clamped */}, step[3] = {0.3, 0.3, 0.3};
    int steps;
    double fmin;
    int rc = tc_simplex_minimize(3, quad, &q, x, step, lo, hi, 2000, 1e-20, 1e-10, &steps, &fmin);
    ck_assert_int_eq(rc, 1);
    ck_assert_int_eq(q.outside, 0);
    ck_assert_double_eq_tol(x[0], 1.0, 1e-8);
    ck_assert_double_eq_tol(x[1], -0.25, 1e-6);
    ck_assert_double_eq_tol(x[2], -1.0, 1e-8);
    ck_assert(x[0] <= hi[0] && x[2] >= lo[2]);
    /* one-sided bounds */
    quad_ctx q2 = {.n = 2, .center = {-4, 4}, .weight = {1, 1}, .lo = lo};
    double y[2] = {0.5, 0.5};
    rc = tc_simplex_minimize(2, quad, &q2, y, step, lo, NULL, 2000, 1e-20, 1e-10, NULL, NULL);
    ck_assert_int_eq(rc, 1);
    ck_assert_int_eq(q2.outside, 0);
    ck_assert_double_eq_tol(y[0], -1.0, 1e-8);
    ck_assert_double_eq_tol(y[1], 4.0, 1e-6);
}
END_TEST

START_TEST(test_step_cap)
{
    for (int cap = 0; cap <= 20; cap += 5) {
        quad_ctx q = {.n = 4, .center = {1, 2, 3, 4}, .weight = {1, 1, 1, 1}};
        double x[4] = {0}, step[4] = {0.01, 0.01, 0.01, 0.01};
        int steps = -1;
        double fmin;
        int rc = tc_simplex_minimize(4, quad, &q, x, step, NULL, NULL, cap, 1e-20, 1e-10, &steps,
                                     &fmin);
        ck_assert_int_eq(rc, 0);        /* far from the minimum: cannot converge that fast */
        ck_assert_int_eq(steps, cap);
        /* evaluations: n+1 to start, then at most n+2 per step */
        ck_assert_int_le(q.calls, 5 + cap * 6);
        ck_assert(fmin < 30.0 + 1e-12);  /* never worse than the start, f(0) = 30 */
    }
}
END_TEST

static double nan_left(const double *x, void *ctx)
{
    (void)ctx;
    if (x[0] < 0)
        return NAN;
    return (x[0] - 0.5) * (x[0] - 0.5) + x[1] * x[1];
}

START_TEST(test_nan_never_wins)
{
    double x[2] = {0.05, 0.3}, step[2] = {-0.2, 0.2};
    double fmin;
    int rc = tc_simplex_minimize(2, nan_left, NULL, x, step, NULL, NULL, 2000, 1e-20, 1e-9, NULL,
                                 &fmin);
    ck_assert_int_eq(rc, 1);
    ck_assert(isfinite(fmin));
    ck_assert_double_eq_tol(x[0], 0.5, 1e-6);
    ck_assert_double_eq_tol(x[1], 0.0, 1e-6);
}
END_TEST

START_TEST(test_bad_args)
{
    quad_ctx q = {.n = 1, .weight = {1}};
    double x[7] = {0}, step[7] = {1, 1, 1, 1, 1, 1, 1};
    double lo[1] = {1}, hi[1] = {0};
    ck_assert_int_eq(tc_simplex_minimize(0, quad, &q, x, step, NULL, NULL, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    ck_assert_int_eq(tc_simplex_minimize(7, quad, &q, x, step, NULL, NULL, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    ck_assert_int_eq(tc_simplex_minimize(1, NULL, &q, x, step, NULL, NULL, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    ck_assert_int_eq(tc_simplex_minimize(1, quad, &q, x, NULL, NULL, NULL, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    ck_assert_int_eq(tc_simplex_minimize(1, quad, &q, x, step, lo, hi, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    ck_assert_int_eq(tc_simplex_minimize(1, quad, &q, x, step, NULL, NULL, -1, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    double zero[1] = {0};
    ck_assert_int_eq(tc_simplex_minimize(1, quad, &q, x, zero, NULL, NULL, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    x[0] = NAN;
    ck_assert_int_eq(tc_simplex_minimize(1, quad, &q, x, step, NULL, NULL, 10, 0, 0, NULL, NULL),
                     TC_ERR_ARG);
    ck_assert_int_eq(q.calls, 0);
}
END_TEST

int main(void)
{
    Suite *s = suite_create("simplex");
    TCase *tc = tcase_create("core");
    tcase_add_test(tc, test_quadratic_all_dims);
    tcase_add_test(tc, test_rosenbrock);
    tcase_add_test(tc, test_bounds_respected);
    tcase_add_test(tc, test_step_cap);
    tcase_add_test(tc, test_nan_never_wins);
    tcase_add_test(tc, test_bad_args);
    suite_add_tcase(s, tc);
    SRunner *sr = srunner_create(s);
    srunner_run_all(sr, CK_NORMAL);
    int failed = srunner_ntests_failed(sr);
    srunner_free(sr);
    return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}
