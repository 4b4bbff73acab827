/* check_average — stillness detector and pose averager (core/average), against hand-made
 * sequences whose spreads are known in closed form, and the q_correct round trip of
 * Section 2.4 through the averager. */
#include "core/average.h"
#include "core/rigid.h"
#include "core/tcmath.h"

#include <check.h>
#include <math.h>
#include <stdlib.h>

#define DEG (M_PI / 180.0)

static tc_pose pose_at(double x, double y, double z, tc_quat q)
{
    tc_pose p = {tc_v3(x, y, z), q};
    return p;
}

START_TEST(avg_two_positions)
{
    tc_avg a;
    tc_avg_init(&a);
    tc_pose p1 = pose_at(1, 2, 3, tc_q_identity()), p2 = pose_at(3, 2, 3, tc_q_identity());
    ck_assert_int_eq(tc_avg_add(&a, &p1), TC_OK);
    ck_assert_int_eq(tc_avg_add(&a, &p2), TC_OK);
    tc_avg_result r;
    ck_assert_int_eq(tc_avg_result_get(&a, &r), TC_OK);
    ck_assert_int_eq(r.n, 2);
    ck_assert_double_eq_tol(r.mean.p.x, 2, 1e-15);
    ck_assert_double_eq_tol(r.mean.p.y, 2, 1e-15);
    ck_assert_double_eq_tol(r.mean.p.z, 3, 1e-15);
    ck_assert_double_eq_tol(r.pos_sd, 1, 1e-12); /* each sample 1 from the mean */
    ck_assert_double_eq_tol(r.angle_sd, 0, 1e-7);
}
END_TEST

START_TEST(avg_far_from_origin)
{
    /* +-1e-4 around 1e6: naive sum of squares would lose it entirely */
    tc_avg a;
    tc_avg_init(&a);
    for (int i = 0; i < 1000; i++) {
        tc_pose p = pose_at(1e6 + (i % 2 ? 1e-4 : -1e-4), -1e6, 5e5, tc_q_identity());
        tc_avg_add(&a, &p);
    }
    tc_avg_result r;
    tc_avg_result_get(&a, &r);
    ck_assert_double_eq_tol(r.mean.p.x, 1e6, 1e-9);
    ck_assert_double_eq_tol(r.pos_sd, 1e-4, 1e-9);
}
END_TEST

START_TEST(avg_sign_alignment)
{
    /* q and -q are the same orientation: the barycenter must not cancel */
    tc_quat q = tc_q_from_axis_angle(tc_v3(1, 2, 3), 0.7);
    tc_avg a;
    tc_avg_init(&a);
    for (int i = 0; i < 10; i++) {
        tc_pose p = pose_at(0, 0, 0, i % 2 ? tc_q_neg(q) : q);
        tc_avg_add(&a, &p);
    }
    tc_avg_result r;
    tc_avg_result_get(&a, &r);
    ck_assert_double_lt(tc_q_angle_between(r.mean.q, q), 1e-9);
    ck_assert_double_lt(r.angle_sd, 1e-7);
}
END_TEST

START_TEST(avg_symmetric_rotations)
{
    /* +-theta about z around q0: mean q0, chordal RMS 2 sin(theta/2) */
    double theta = 0.2;
    tc_quat q0 = tc_q_from_axis_angle(tc_v3(0, 1, 0), 0.4);
    tc_avg a;
    tc_avg_init(&a);
    for (int i = 0; i < 6; i++) {
        tc_quat d = tc_q_from_axis_angle(tc_v3(0, 0, 1), i % 2 ? theta : -theta);
        tc_pose p = pose_at(0, 0, 0, tc_q_mul(d, q0));
        tc_avg_add(&a, &p);
    }
    tc_avg_result r;
    tc_avg_result_get(&a, &r);
    ck_assert_double_lt(tc_q_angle_between(r.mean.q, q0), 1e-12);
    ck_assert_double_eq_tol(r.angle_sd, 2 * sin(theta / 2), 1e-9);
}
END_TEST

START_TEST(avg_matches_direct_computation)
{
    /* random small spread: mean against tc_q_average, spread against a second pass */
    srand(7);
    enum { N = 500 };
    tc_quat qs[N];
    tc_vec3 ps[N];
    tc_quat base = tc_q_from_axis_angle(tc_v3(0.3, -1, 0.5), 2.0);
    tc_avg a;
    tc_avg_init(&a);
    for (int i = 0; i < N; i++) {
        tc_vec3 ax = tc_v3(rand() / (double)RAND_MAX - 0.5, rand() / (double)RAND_MAX - 0.5,
                           rand() / (double)RAND_MAX - 0.5);
        qs[i] = tc_q_mul(tc_q_from_axis_angle(ax, 0.02 * rand() / (double)RAND_MAX), base);
        if (i % 3 == 0)
            qs[i] = tc_q_neg(qs[i]);
        ps[i] = tc_v3(rand() / (double)RAND_MAX, 10 + rand() / (double)RAND_MAX, -3);
        tc_pose p = {ps[i], qs[i]};
        tc_avg_add(&a, &p);
    }
    tc_avg_result r;
    tc_avg_result_get(&a, &r);
    tc_quat qm = tc_q_average(qs, NULL, N);
    ck_assert_double_lt(tc_q_angle_between(qm, r.mean.q), 1e-12);
    double mx = 0, my = 0, mz = 0;
    for (int i = 0; i < N; i++) {
        mx += ps[i].x / N;
        my += ps[i].y / N;
        mz += ps[i].z / N;
    }
    double s2 = 0, a2 = 0;
    for (int i = 0; i < N; i++) {
        tc_vec3 d = tc_v3_sub(ps[i], tc_v3(mx, my, mz));
        s2 += tc_v3_dot(d, d) / N;
        double th = tc_q_angle_between(qs[i], qm);
        a2 += pow(2 * sin(th / 2), 2) / N;
    }
    ck_assert_double_eq_tol(r.mean.p.x, mx, 1e-12);
    ck_assert_double_eq_tol(r.mean.p.y, my, 1e-12);
    ck_assert_double_eq_tol(r.pos_sd, sqrt(s2), 1e-12);
    ck_assert_double_eq_tol(r.angle_sd, sqrt(a2), 1e-9);
}
END_TEST

START_TEST(avg_rejects_bad_samples)
{
    tc_avg a;
    tc_avg_init(&a);
    tc_avg_result r;
    ck_assert_int_eq(tc_avg_result_get(&a, &r), TC_ERR_ARG);
    tc_pose bad = pose_at(NAN, 0, 0, tc_q_identity());
    ck_assert_int_eq(tc_avg_add(&a, &bad), TC_ERR_ARG);
    tc_pose zq = pose_at(0, 0, 0, tc_q(0, 0, 0, 0));
    ck_assert_int_eq(tc_avg_add(&a, &zq), TC_ERR_ARG);
    tc_pose inf = pose_at(0, 0, 0, tc_q(INFINITY, 0, 0, 0));
    ck_assert_int_eq(tc_avg_add(&a, &inf), TC_ERR_ARG);
    ck_assert_int_eq(a.n, 0);
}
END_TEST

/* ---- stillness ---- */

static tc_still *make_still(double window, double max_pos, double max_angle_deg, int cap)
{
    tc_still_config c;
    tc_still_config_default(&c);
    c.window_s = window;
    c.max_pos = max_pos;
    c.max_angle = max_angle_deg * DEG;
    tc_still *st;
    ck_assert_int_eq(tc_still_create(&c, cap, &st), TC_OK);
    return st;
}

#define MS 1000000LL

START_TEST(still_needs_full_window)
{
    tc_still *st = make_still(0.5, 0.01, 0.1, 1000);
    tc_still_state s;
    tc_pose p = pose_at(5, 6, 7, tc_q_identity());
    for (int i = 0; i <= 60; i++) {
        tc_still_add(st, i * 10 * MS, &p, &s);
        /* 100 Hz: sample 50 is the first at 0.5 s after the first */
        ck_assert_int_eq(s.still, i >= 50);
    }
    ck_assert_double_eq_tol(s.mean.p.x, 5, 1e-12);
    ck_assert_double_ge(s.span_s, 0.5);
    tc_still_destroy(st);
}
END_TEST

START_TEST(still_after_a_jump)
{
    tc_still *st = make_still(0.5, 0.01, 0.1, 1000);
    tc_still_state s;
    tc_pose a = pose_at(0, 0, 0, tc_q_identity()), b = pose_at(1, 0, 0, tc_q_identity());
    for (int i = 0; i < 100; i++)
        tc_still_add(st, i * 10 * MS, &a, &s);
    ck_assert(s.still);
    /* jump at t = 1.00 s: not still until the window holds only the new place */
    for (int i = 100; i < 200; i++) {
        tc_still_add(st, i * 10 * MS, &b, &s);
        ck_assert_int_eq(s.still, i >= 150);
    }
    ck_assert_double_eq_tol(s.mean.p.x, 1, 1e-12);
    tc_still_destroy(st);
}
END_TEST

START_TEST(still_position_threshold)
{
    /* alternating +-d along x: RMS spread exactly d */
    double lim = 0.01;
    for (int k = 0; k < 2; k++) {
        double d = k ? 0.011 : 0.009;
        tc_still *st = make_still(0.2, lim, 0.1, 1000);
        tc_still_state s;
        for (int i = 0; i < 100; i++) {
            tc_pose p = pose_at(3 + (i % 2 ? d : -d), 0, 0, tc_q_identity());
            tc_still_add(st, i * 5 * MS, &p, &s);
        }
        /* an odd count leaves the mean d/n off centre: RMS d sqrt(1 - 1/n^2) */
        double n = s.n, want = s.n % 2 ? d * sqrt(1 - 1 / (n * n)) : d;
        ck_assert_double_eq_tol(s.pos_spread, want, 1e-12);
        ck_assert_int_eq(s.still, !k);
        tc_still_destroy(st);
    }
}
END_TEST

START_TEST(still_angle_threshold)
{
    for (int k = 0; k < 2; k++) {
        double th = (k ? 0.11 : 0.09) * DEG;
        tc_still *st = make_still(0.2, 0.01, 0.1, 1000);
        tc_still_state s;
        for (int i = 0; i < 100; i++) {
            tc_pose p = pose_at(0, 0, 0, tc_q_from_axis_angle(tc_v3(1, 0, 0), i % 2 ? th : -th));
            tc_still_add(st, i * 5 * MS, &p, &s);
        }
        ck_assert_double_eq_tol(s.angle_spread, 2 * sin(th / 2), 2e-3 * th); /* odd-count offset */
        ck_assert_int_eq(s.still, !k);
        tc_still_destroy(st);
    }
}
END_TEST

START_TEST(still_clock_backwards_resets)
{
    tc_still *st = make_still(0.1, 0.01, 0.1, 1000);
    tc_still_state s;
    tc_pose p = pose_at(0, 0, 0, tc_q_identity());
    for (int i = 0; i < 30; i++)
        tc_still_add(st, 1000 * MS + i * 10 * MS, &p, &s);
    ck_assert(s.still);
    tc_still_add(st, 0, &p, &s);
    ck_assert(!s.still);
    ck_assert_int_eq(s.n, 1);
    tc_still_destroy(st);
}
END_TEST

START_TEST(still_capacity_too_small)
{
    /* 10 samples at 100 Hz cover 90 ms: a 0.5 s window can never be full */
    tc_still *st = make_still(0.5, 0.01, 0.1, 10);
    tc_still_state s;
    tc_pose p = pose_at(0, 0, 0, tc_q_identity());
    for (int i = 0; i < 200; i++) {
        tc_still_add(st, i * 10 * MS, &p, &s);
        ck_assert(!s.still);
        ck_assert_int_le(s.n, 10);
    }
    tc_still_destroy(st);
}
END_TEST

START_TEST(still_bad_config_and_samples)
{
    tc_still_config c;
    tc_still_config_default(&c);
    ck_assert_int_eq(tc_still_config_check(&c), TC_OK);
    tc_still *st;
    c.window_s = 0;
    ck_assert_int_eq(tc_still_create(&c, 100, &st), TC_ERR_ARG);
    tc_still_config_default(&c);
    c.max_pos = NAN;
    ck_assert_int_eq(tc_still_config_check(&c), TC_ERR_ARG);
    tc_still_config_default(&c);
    c.min_samples = 1;
    ck_assert_int_eq(tc_still_config_check(&c), TC_ERR_ARG);
    tc_still_config_default(&c);
    ck_assert_int_eq(tc_still_create(&c, 2, &st), TC_ERR_ARG); /* below min_samples */
    st = make_still(0.1, 0.01, 0.1, 100);
    tc_pose bad = pose_at(0, INFINITY, 0, tc_q_identity());
    ck_assert_int_eq(tc_still_add(st, 0, &bad, NULL), TC_ERR_ARG);
    tc_still_destroy(st);
}
END_TEST

/* ---- Section 2.4 through the averager ---- */

START_TEST(qcorrect_round_trip)
{
    /* True sensor orientation qc in {F}; the tracker reports in its base frame, related by
     * the level-1 rotation qR (q_F = qR q_base), with a constant orientation error E (the
     * local warp) and noise. Averaged readings mapped by qR give qc back. */
    srand(3);
    tc_quat qc = tc_q_from_axis_angle(tc_v3(0.2, 0.1, 1), 0.785);
    tc_quat qR = tc_q_from_axis_angle(tc_v3(1, -1, 0.3), 0.05);
    tc_quat E = tc_q_from_axis_angle(tc_v3(0, 1, 1), 2 * DEG);
    tc_vec3 a = tc_v3(1, 0, 0), b = tc_v3(0, 1, 0.2);
    tc_quat truth[3] = {qc, tc_q_mul(tc_q_from_axis_angle(a, 30 * DEG), qc),
                        tc_q_mul(tc_q_from_axis_angle(b, 25 * DEG), qc)};
    tc_quat meas[3];
    for (int s = 0; s < 3; s++) {
        tc_avg avg;
        tc_avg_init(&avg);
        for (int i = 0; i < 400; i++) {
            tc_vec3 ax = tc_v3(rand() / (double)RAND_MAX - 0.5, rand() / (double)RAND_MAX - 0.5,
                               rand() / (double)RAND_MAX - 0.5);
            tc_quat noise = tc_q_from_axis_angle(ax, 0.1 * DEG * (rand() / (double)RAND_MAX));
            tc_quat q_base = tc_q_mul(tc_q_conj(qR), tc_q_mul(noise, tc_q_mul(E, truth[s])));
            tc_pose p = {tc_v3(1, 2, 3), i % 2 ? tc_q_neg(q_base) : q_base};
            tc_avg_add(&avg, &p);
        }
        tc_avg_result r;
        tc_avg_result_get(&avg, &r);
        meas[s] = tc_q_mul(qR, r.mean.q);
    }
    tc_quat got;
    ck_assert_int_eq(tc_qcorrect(a, b, meas[0], meas[1], meas[2], &got), TC_OK);
    ck_assert_double_lt(tc_q_angle_between(got, qc), 0.05 * DEG);
    /* without the warp correction of q q'^*, q0 alone would be 2 degrees off */
    ck_assert_double_gt(tc_q_angle_between(meas[0], qc), 1.5 * DEG);
}
END_TEST

static Suite *suite(void)
{
    Suite *s = suite_create("average");
    TCase *t = tcase_create("avg");
    tcase_add_test(t, avg_two_positions);
    tcase_add_test(t, avg_far_from_origin);
    tcase_add_test(t, avg_sign_alignment);
    tcase_add_test(t, avg_symmetric_rotations);
    tcase_add_test(t, avg_matches_direct_computation);
    tcase_add_test(t, avg_rejects_bad_samples);
    suite_add_tcase(s, t);
    t = tcase_create("still");
    tcase_add_test(t, still_needs_full_window);
    tcase_add_test(t, still_after_a_jump);
    tcase_add_test(t, still_position_threshold);
    tcase_add_test(t, still_angle_threshold);
    tcase_add_test(t, still_clock_backwards_resets);
    tcase_add_test(t, still_capacity_too_small);
    tcase_add_test(t, still_bad_config_and_samples);
    suite_add_tcase(s, t);
    t = tcase_create("qcorrect");
    tcase_add_test(t, qcorrect_round_trip);
    suite_add_tcase(s, t);
    return s;
}

int main(void)
{
    SRunner *sr = srunner_create(suite());
    srunner_run_all(sr, CK_NORMAL);
    int failed = srunner_ntests_failed(sr);
    srunner_free(sr);
    return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}
