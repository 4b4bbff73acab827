/* bench_calib — per-sample cost of each calibration level through the public API, and the
 * agreement of the bounded simplex with the Jacobian solver.
 *
 *   bench_calib [--samples N] [--repeat R] [--cal CAL.tcal --test TEST.csv]
 *
 * Without --cal it builds synthetic warped grids (7x5x3 at 4.1 in, and 25x25x25) in
 * process: a smooth field warp, a local bump near a "metal" point, an orientation error
 * field and an unknown rigid offset. Timings are medians over R runs of N samples each,
 * after a warm-up run, single thread, CLOCK_MONOTONIC. */
#include "bench_util.h"
#include "core/tcmath.h"
#include "io/calfile.h"
#include "io/csv.h"
#include "io/gridfile.h"
#include "trackcal/calib.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static double urand(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return (double)(rng_state >> 11) / 9007199254740992.0;
}

/* The synthetic room: correct (user frame) -> tracked (tracker frame). */
static const double off_angle = 0.35;
static tc_vec3 warp(tc_vec3 p, double scale)
{
    double x = p.x / scale, y = p.y / scale, z = p.z / scale;
    tc_vec3 d = tc_v3(0.30 * sin(x / 6) + 0.002 * x * y, 0.02 * cos(y / 5) * x, 0.15 * sin((x + z) / 7));
    tc_vec3 c = tc_v3(26, 4, 2); /* local bump near a "monitor" */
    tc_vec3 r = tc_v3_sub(tc_v3(x, y, z), c);
    double g = 0.4 * exp(-tc_v3_dot(r, r) / 18);
    d = tc_v3_add(d, tc_v3(g, -0.5 * g, 0.3 * g));
    return tc_v3_add(p, tc_v3_scale(d, scale));
}
static tc_quat qwarp(tc_vec3 p, double scale)
{
    tc_vec3 a = tc_v3(0.05 * sin(p.x / scale / 8), 0.05 * cos(p.y / scale / 6), p.z / scale / 600);
    return tc_q_from_axis_angle(a, tc_v3_norm(a));
}
static tc_pose track(tc_pose truth, double scale)
{
    tc_quat off = tc_q_from_axis_angle(tc_v3(0.2, 0.1, 1), off_angle);
    tc_vec3 w = tc_v3_sub(warp(truth.p, scale), tc_v3(3, -2, 1));
    tc_pose out;
    out.p = tc_q_rotate(tc_q_conj(off), w);
    out.q = tc_q_normalize(tc_q_mul(tc_q_conj(off), tc_q_mul(tc_q_conj(qwarp(truth.p, scale)), truth.q)));
    return out;
}

static tc_calib *synthetic(int l, int m, int n, double h, double scale)
{
    int np = l * m * n;
    tc_vec3 *c = malloc(np * sizeof *c), *t = malloc(np * sizeof *t);
    tc_quat *q = malloc(np * sizeof *q);
    tc_quat qc = tc_q_from_axis_angle(tc_v3(0, 0, 1), 0.2);
    for (int k = 0; k < n; k++)
        for (int j = 0; j < m; j++)
            for (int i = 0; i < l; i++) {
                int v = i + l * (j + m * k);
                c[v] = tc_v3(i * h, j * h, k * h);
                tc_pose tr = track((tc_pose){c[v], qc}, scale);
                t[v] = tr.p;
                q[v] = tr.q;
            }
    tc_grid g = {{l, m, n}, c, t, q, qc};
    tc_calib *cal = NULL;
    if (tc_calib_build(&g, NULL, &cal, NULL) != TC_OK) {
        fprintf(stderr, "bench_calib: synthetic build failed\n");
        exit(1);
    }
    free(c);
    free(t);
    free(q);
    return cal;
}

static volatile double sink;

/* Median ns per sample of tc_calib_apply over repeat runs. */
static double time_level(const tc_calib *cal, const tc_apply_options *ao, const tc_pose *in, int n, int repeat)
{
    double runs[64];
    if (repeat > 64)
        repeat = 64;
    tc_result r;
    for (int i = 0; i < n; i++) /* warm-up */
        tc_calib_apply(cal, ao, &in[i], &r);
    for (int k = 0; k < repeat; k++) {
        double t0 = bench_now_ns(), acc = 0;
        for (int i = 0; i < n; i++) {
            tc_calib_apply(cal, ao, &in[i], &r);
            acc += r.pose.p.x;
        }
        runs[k] = (bench_now_ns() - t0) / n;
        sink = acc;
    }
    qsort(runs, (size_t)repeat, sizeof runs[0], bench_cmp_double);
    return runs[repeat / 2];
}

static tc_pose *random_samples(int n, int l, int m, int nn, double h, double scale)
{
    tc_pose *s = malloc((size_t)n * sizeof *s);
    for (int i = 0; i < n; i++) {
        tc_vec3 p = tc_v3(urand() * (l - 1) * h, urand() * (m - 1) * h, urand() * (nn - 1) * h);
        tc_quat q = tc_q_normalize(tc_q(urand() - .5, urand() - .5, urand() - .5, urand() - .5));
        s[i] = track((tc_pose){p, q}, scale);
    }
    return s;
}

static void report(const char *name, const tc_calib *cal, const tc_pose *in, int n, int repeat)
{
    tc_apply_options ao;
    tc_apply_options_default(cal, &ao);
    int dim[3];
    tc_calib_dims(cal, dim);
    printf("%s (%dx%dx%d grid, %d samples x %d runs)\n", name, dim[0], dim[1], dim[2], n, repeat);
    for (int level = 1; level <= 3; level++) {
        ao.level = level;
        ao.solver = TC_SOLVER_NEWTON;
        ao.max_steps = 0;
        printf("  level %d%-18s %9.1f ns/sample\n", level, level == 3 ? " (newton)" : "",
               time_level(cal, &ao, in, n, repeat));
    }
    ao.level = 3;
    ao.solver = TC_SOLVER_SIMPLEX;
    ao.max_steps = 0;
    int simplex_n = n > 20000 ? 20000 : n;
    printf("  level 3 (simplex, default cap) %9.1f ns/sample\n", time_level(cal, &ao, in, simplex_n, repeat));
}

/* Fraction of in-grid samples where the simplex at cap agrees with Newton within tol cells. */
static void agreement(const tc_calib *cal, const tc_pose *in, int n)
{
    static const int caps[] = {25, 50, 75, 100, 150, 200, 300, 400};
    printf("  simplex vs newton, in-grid samples agreeing within 1e-4 cell on every axis:\n");
    tc_apply_options an, as;
    tc_apply_options_default(cal, &an);
    an.level = 3;
    an.solver = TC_SOLVER_NEWTON;
    an.max_steps = 0;
    as = an;
    as.solver = TC_SOLVER_SIMPLEX;
    for (size_t c = 0; c < sizeof caps / sizeof caps[0]; c++) {
        as.max_steps = caps[c];
        int total = 0, agree = 0, steps = 0;
        for (int i = 0; i < n; i++) {
            tc_result rn, rs;
            tc_calib_apply(cal, &an, &in[i], &rn);
            if (rn.level != 3)
                continue;
            tc_calib_apply(cal, &as, &in[i], &rs);
            total++;
            steps += rs.steps;
            int ok = rs.level == 3;
            for (int a = 0; a < 3 && ok; a++)
                ok = fabs(rs.uvw[a] - rn.uvw[a]) <= 1e-4;
            agree += ok;
        }
        printf("    cap %3d: %6.2f%% of %d (mean %.1f steps)\n", caps[c], 100.0 * agree / (total ? total : 1),
               total, (double)steps / (total ? total : 1));
    }
}

int main(int argc, char **argv)
{
    int n = 200000, repeat = 7;
    const char *calpath = NULL, *testpath = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--samples") && i + 1 < argc)
            n = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--repeat") && i + 1 < argc)
            repeat = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--cal") && i + 1 < argc)
            calpath = argv[++i];
        else if (!strcmp(argv[i], "--test") && i + 1 < argc)
            testpath = argv[++i];
        else {
            fprintf(stderr, "usage: bench_calib [--samples N] [--repeat R] [--cal CAL.tcal --test TEST.csv]\n");
            return 2;
        }
    }
    if (n < 100 || repeat < 1) {
        fprintf(stderr, "bench_calib: --samples >= 100, --repeat >= 1\n");
        return 2;
    }
    if (calpath) {
        char err[512];
        tc_calib *cal;
        tc_testfile tf;
        if (tc_calfile_load(calpath, &cal, NULL, err, sizeof err) != TC_OK ||
            !testpath || tc_testfile_read(testpath, &tf, err, sizeof err) != 0) {
            fprintf(stderr, "bench_calib: %s\n", testpath ? err : "--cal needs --test");
            return 1;
        }
        /* Cycle the test points to n samples. */
        tc_pose *in = malloc((size_t)n * sizeof *in);
        for (int i = 0; i < n; i++)
            in[i] = tf.tracked[i % tf.n];
        report(calpath, cal, in, n, repeat);
        agreement(cal, in, tf.n);
        return 0;
    }
    tc_calib *small = synthetic(7, 5, 3, 4.1, 1.0);
    tc_pose *in = random_samples(n, 7, 5, 3, 4.1, 1.0);
    report("synthetic warp, 4.1 in spacing", small, in, n, repeat);
    agreement(small, in, 20000);
    /* Same room volume, much finer grid: level-2 cost must not grow with the grid. */
    double h = 4.1 * 6 / 24;
    tc_calib *big = synthetic(25, 25, 25, h, 1.0);
    tc_pose *inb = random_samples(n, 25, 25, 25, h, 1.0);
    tc_apply_options ao;
    tc_apply_options_default(big, &ao);
    ao.level = 2;
    double t_big = time_level(big, &ao, inb, n, repeat);
    tc_apply_options_default(small, &ao);
    ao.level = 2;
    double t_small = time_level(small, &ao, in, n, repeat);
    printf("level 2 on 25x25x25: %.1f ns/sample vs %.1f on 7x5x3 (ratio %.2f)\n", t_big, t_small, t_big / t_small);
    tc_calib_destroy(small);
    tc_calib_destroy(big);
    free(in);
    free(inb);
    return 0;
}
